"""Short fit probes on the first frames of the Fox sample, scored in 3D against the exact motion.

    python benchmarks/fit_probe.py --out runs/probe/base [--frames 5] [--phase2] [--rig RIG]
        [--set phase1.w_depth=10.0 --set 'phase1.depth_scale="median"' ...] [--tracks gt] [--no-depth]

Why: a full 16-frame fit takes ~15 minutes on 2 cores, and its PSNR cannot say *where* the motion is
wrong. The fit moves the cloud's own points, so they can be compared one to one with the same points
posed by the ground-truth motion (the Fox's true skeleton at the binding frame, skinned by the rig code,
driven by the ground truth's world-space joint motion: ``evaluate.clip_from_ground_truth``). This prints
one JSON line: the training-view PSNR of the fit's frames (frame 0, the bind pose, included), the mean
point error and its RMS along the driving camera's x / y / z (z = depth) axes, the mean error along z per
frame (a drift of the whole subject in depth), the novel-view PSNR
(mean over the sample's novel cameras, frames 1..N-1), and wall time. Settings start from the ``quick``
preset with Phase 2 off (``--phase2`` turns it on) and take ``--set key.path=JSON`` overrides.

Results: benchmarks/fit_results.md ("Depth term and Phase 2 probes").
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def oracle_rig(sample: Path, cloud, work: Path):
    """The cloud rigged with the ground truth's skeleton at the binding frame (weights by the rig code)."""
    from rigpapr_fit.rig import rig_asset
    from rigpapr_fit.rig.rigfile import read_rignet, transfer_rig, write_rignet

    with np.load(sample / "gt" / "joints.npz") as z:
        names = [str(n) for n in z["names"]]
        parents, positions = z["parents"], z["positions"][0]
    txt = write_rignet(work / "oracle_rig.txt", names, parents, positions)
    res = transfer_rig(read_rignet(txt), cloud.points.positions)
    return rig_asset(cloud, result=res)


def exact_motion(sample: Path, cloud, gt):
    """The cloud posed by the exact motion: the oracle rig driven by the ground truth's world-space joints."""
    from rigpapr_fit.evaluate.evaluate import clip_from_ground_truth

    with tempfile.TemporaryDirectory() as tmp:
        orc = oracle_rig(sample, cloud, Path(tmp))
    return replace(orc, animations=[clip_from_ground_truth(gt, orc)])


def novel_psnr(ren, feats, infl, gt, x, f: int) -> float:
    """Mean PSNR over the ground truth's novel cameras of the points ``x`` [N, 3] rendered at frame ``f``."""
    from rigpapr_fit.evaluate.metrics import image_metrics

    ps = []
    for k, (_, cam, _) in enumerate(gt.novel):
        with torch.no_grad():
            img = ren.render_image(
                torch.as_tensor(x, dtype=torch.float32), feats, infl, cam
            ).rgb.clamp(0, 1)
        ps.append(image_metrics(img, torch.as_tensor(gt.novel_frame(k, f))).psnr)
    return float(np.mean(ps))


def frame_errors(asset, truth, gt, frames: int):
    """Per frame 1..frames-1: (the asset's point errors against ``truth`` in the driving camera's axes [N, 3],
    the mean novel-view PSNR of the asset's render)."""
    from rigpapr_io.render.renderer import renderer_from_asset_state

    rot = np.asarray(gt.camera.world_to_cam, np.float64)[:3, :3]
    ren = renderer_from_asset_state(asset.renderer).eval()
    feats, infl = torch.as_tensor(asset.points.features), torch.as_tensor(asset.points.influence)
    for f in range(1, frames):
        x = asset.pose(f)
        err = (x.astype(np.float64) - truth.pose(f, 0).astype(np.float64)) @ rot.T
        yield err, novel_psnr(ren, feats, infl, gt, x, f)


def main(argv=None) -> int:
    from rigpapr_fit.evaluate.evaluate import load_ground_truth
    from rigpapr_fit.fit.api import fit
    from rigpapr_fit.fit.inputs import load_video_inputs
    from rigpapr_fit.fit.settings import FitSettings
    from rigpapr_io.formats import load

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample", default=str(ROOT / "samples/fox"))
    ap.add_argument(
        "--rig", default=None, help="rig asset of the sample's cloud (default: auto-rig in the fit)"
    )
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--phase2", action="store_true", help="run Phase 2 too")
    ap.add_argument(
        "--set", action="append", default=[], metavar="KEY=JSON", help="override a fit setting"
    )
    ap.add_argument("--tracks", choices=["builtin", "gt"], default="builtin")
    ap.add_argument("--no-depth", action="store_true")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    sample = Path(a.sample)
    s = FitSettings.preset_named("quick").with_overrides(
        [
            f"phase2.enabled={json.dumps(a.phase2)}",
            f"max_frames={a.frames}",
            "write_preview=false",
            f"num_threads={json.dumps(a.threads)}",
            *a.set,
        ]
    )
    cloud = load(sample / "cloud.usdc")
    rig = load(a.rig) if a.rig else None
    video = load_video_inputs(
        sample / "video/frames",
        sample / "video/camera.json",
        masks=sample / "video/masks",
        depth=None if a.no_depth else sample / "video/depth",
        tracks=sample / "gt/tracks.npz" if a.tracks == "gt" else None,
        max_frames=a.frames,
    )
    t0 = time.time()
    res = fit(cloud, rig, video, s, a.out, progress=False)
    wall = time.time() - t0
    asset = res.asset
    gt = load_ground_truth(sample)
    truth = exact_motion(sample, cloud, gt)
    rows = []
    for err, novel in frame_errors(asset, truth, gt, a.frames):
        rows.append(
            [np.linalg.norm(err, axis=1).mean(), *np.sqrt((err**2).mean(0)), novel, *err.mean(0)]
        )
    r = np.array(rows)
    m = res.metrics["final"] if "final" in res.metrics else res.metrics["phase1"]
    print(
        json.dumps(
            {
                "set": a.set,
                "rig": a.rig or "auto",
                "phase2": a.phase2,
                "tracks": a.tracks,
                "depth": not a.no_depth,
                "train_psnr": round(m["psnr_mean"], 3),
                "point_error": round(float(r[:, 0].mean()), 3),
                "rms_xyz_camera": [round(float(v), 3) for v in r[:, 1:4].mean(0)],
                "novel_psnr": round(float(r[:, 4].mean()), 3),
                "per_frame_error": [round(float(v), 2) for v in r[:, 0]],
                "per_frame_novel": [round(float(v), 2) for v in r[:, 4]],
                "per_frame_offset_z": [round(float(v), 2) for v in r[:, 7]],
                "wall_s": round(wall, 1),
            }
        )
    )
    return 0


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    sys.exit(main())
