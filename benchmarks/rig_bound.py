"""How much of the exact motion a rig can express: the fit's ceiling, scored like the fit.

    python benchmarks/rig_bound.py [--sample samples/fox] [--frames 1,3,5,7,9,11,13,15] [--rig RIG]
                                   [--rig-set KEY=JSON ...] [--threads 1] [--json OUT.json]

Why: the fit moves the cloud's points only through the rig (Phase 1: per-frame joint rotations and the root
translation with the rig's weights; Phase 2 also refines per-point weights). If a rig cannot place the
points where the true motion puts them, no loss can reach the true motion's novel-view PSNR. For each
frame this finds the rig's pose closest to the exact motion's points in 3D (least squares over every
point, no images: an oracle that knows the true positions), then the poses of all listed frames together
with one set of per-point weights (Phase 2's degrees of freedom), and scores each by the same novel-view
PSNR as `rigpapr eval` (mean over the sample's novel cameras) and by the mean point error in scene units.
The exact motion itself (the Fox's true skeleton and weights driven by the ground truth) is the reference.

Rig: the auto-rig of the sample's cloud (default settings, or ``--rig-set`` overrides of RigSettings), or
``--rig`` (a rigged asset of the same cloud). The exact motion is itself the true skeleton skinned with the
rig code's weights (``fit_probe.exact_motion``), so for the auto-rig the pose-only gap is its skeleton's
(joint placement and count), not its weighting method's. Results: benchmarks/fit_results.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from rigpapr_fit.evaluate.rig_bound import fit_pose, fit_pose_and_weights  # noqa: E402


def main(argv=None) -> int:
    from fit_probe import exact_motion, novel_psnr

    from rigpapr_fit.evaluate.evaluate import load_ground_truth
    from rigpapr_fit.fit.model import TorchRig
    from rigpapr_fit.rig import rig_asset
    from rigpapr_fit.rig.settings import RigSettings
    from rigpapr_io.formats import load
    from rigpapr_io.render.renderer import renderer_from_asset_state

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample", default=str(ROOT / "samples/fox"))
    ap.add_argument("--frames", default="1,3,5,7,9,11,13,15")
    ap.add_argument(
        "--rig", default=None, help="a rigged asset of the sample's cloud (default: the auto-rig)"
    )
    ap.add_argument(
        "--rig-set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override an auto-rig setting (RigSettings field), repeatable",
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the results here")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    sample = Path(a.sample)
    frames = [int(f) for f in a.frames.split(",")]
    t0 = time.time()
    cloud = load(sample / "cloud.usdc")
    gt = load_ground_truth(sample)
    truth = exact_motion(sample, cloud, gt)
    if a.rig:
        rigged = load(a.rig)
        rig_name = a.rig
    else:
        over = {}
        for kv in a.rig_set:
            k, _, v = kv.partition("=")
            over[k] = json.loads(v)
        rigged = rig_asset(cloud, replace(RigSettings(), **over)) if over else rig_asset(cloud)
        rig_name = "auto-rig" + (f" {over}" if over else "")
    if rigged.points.positions.shape != cloud.points.positions.shape:
        raise SystemExit(
            f"{a.rig}: {rigged.points.positions.shape[0]} points, the cloud has "
            f"{cloud.points.positions.shape[0]}"
        )
    rig = TorchRig.from_skeleton(rigged.skeleton)
    p0 = torch.as_tensor(rigged.points.positions, dtype=torch.float32)
    w0 = torch.as_tensor(rigged.skin.dense(rigged.num_joints), dtype=torch.float32)
    ren = renderer_from_asset_state(cloud.renderer).eval()
    feats = torch.as_tensor(cloud.points.features)
    infl = torch.as_tensor(cloud.points.influence)

    def novel(x, f):
        return novel_psnr(ren, feats, infl, gt, x, f)

    targets = [torch.as_tensor(truth.pose(f, 0), dtype=torch.float32) for f in frames]
    omega, root = torch.zeros(rig.num_joints, 3), rig.base_t[0].detach().clone()
    oms, rts = [], []
    for f, x in zip(frames, targets):  # each frame starts from the previous one's pose
        omega, root = fit_pose(rig, p0, w0, x, omega, root)
        oms.append(omega)
        rts.append(root)
    om, rt, w = fit_pose_and_weights(rig, p0, w0, targets, oms, rts)
    rows = []
    for i, (f, x) in enumerate(zip(frames, targets)):
        with torch.no_grad():
            xp = rig.deform(p0, w0, oms[i], rts[i])
            xw = rig.deform(p0, w, om[i], rt[i])
        rows.append(
            {
                "frame": f,
                "exact_novel": novel(x.numpy(), f),
                "pose_novel": novel(xp.numpy(), f),
                "pose_error": float((xp - x).norm(dim=1).mean()),
                "weights_novel": novel(xw.numpy(), f),
                "weights_error": float((xw - x).norm(dim=1).mean()),
            }
        )
        print(
            json.dumps(
                {k: round(v, 3) if isinstance(v, float) else v for k, v in rows[-1].items()}
            ),
            flush=True,
        )
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "frame"}
    out = {
        "rig": rig_name,
        "joints": rig.num_joints,
        "frames": frames,
        "per_frame": rows,
        "mean": mean,
        "wall_s": round(time.time() - t0, 1),
    }
    print(
        f"{rig_name} ({rig.num_joints} joints), frames {a.frames}: novel PSNR exact {mean['exact_novel']:.2f} | "
        f"best pose {mean['pose_novel']:.2f} (error {mean['pose_error']:.2f}) | best pose + weights "
        f"{mean['weights_novel']:.2f} (error {mean['weights_error']:.2f}) | {out['wall_s']:.0f} s"
    )
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    sys.exit(main())
