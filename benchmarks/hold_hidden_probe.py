"""Counterfactual on a fit: the joints the driving camera cannot see held at the binding pose.

    python benchmarks/hold_hidden_probe.py FIT_DIR/asset.usdc FRAMES THRESHOLD [THRESHOLD ...]

For a fit of the first FRAMES frames of samples/fox (e.g. a `fit_probe.py --frames 9` output), prints the
fit's mean point error against the exact motion (oracle rig, as in fit_probe.py) and its novel-view PSNR, the
per-joint error of the worst joints with the share of their points attended (weight >= 0.05) at the binding
frame in the training view, then the same two numbers with every joint visible less than THRESHOLD (and its
subtree) held at the binding frame's local rotation. Results: benchmarks/fit_results.md ("Holding what the
camera cannot see").
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

from fit_probe import exact_motion, frame_errors  # noqa: E402


def score(asset, truth, gt, frames: int):
    """(point error [frames-1, N] in scene units, mean novel-view PSNR) of ``asset`` against the exact motion."""
    rows = list(frame_errors(asset, truth, gt, frames))
    return np.stack([np.linalg.norm(e, axis=1) for e, _ in rows]), float(
        np.mean([p for _, p in rows])
    )


def main(argv=None) -> int:
    from rigpapr_fit.evaluate.evaluate import load_ground_truth
    from rigpapr_io.formats import load
    from rigpapr_io.render.renderer import renderer_from_asset_state

    argv = sys.argv[1:] if argv is None else argv
    torch.set_num_threads(1)
    sample = ROOT / "samples" / "fox"
    asset, frames = load(argv[0]), int(argv[1])
    gt = load_ground_truth(sample)
    truth = exact_motion(sample, load(sample / "cloud.usdc"), gt)
    # visibility at the binding frame in the training view: points attended with weight >= 0.05 by some ray
    ren = renderer_from_asset_state(asset.renderer).eval()
    feats, infl = torch.as_tensor(asset.points.features), torch.as_tensor(asset.points.influence)
    p0 = torch.as_tensor(asset.pose(0))
    with torch.no_grad():
        o, d = gt.camera.rays(dtype=torch.float32)
        r = ren.render_rays(p0, feats, infl, o, d)
    vis = np.zeros(len(p0), bool)
    vis[r.indices[(r.indices >= 0) & (r.weights >= 0.05)].numpy()] = True
    dom = asset.skin.joint_indices[np.arange(len(p0)), asset.skin.joint_weights.argmax(1)]
    names, parents = asset.skeleton.names, asset.skeleton.parents
    nb = len(names)
    vf = np.array([vis[dom == b].mean() if (dom == b).any() else 1.0 for b in range(nb)])
    cnt = np.bincount(dom, minlength=nb)
    e, ps = score(asset, truth, gt, frames)
    print("fit: point error %.3f novel %.3f" % (e.mean(), ps))
    pj = np.array([e[:, dom == b].mean() if cnt[b] else 0 for b in range(nb)])
    for b in np.argsort(-pj)[:14]:
        print(f"  {names[b]:>14} n={cnt[b]:5d} visible={vf[b]:.2f} err={pj[b]:.2f}")
    anim = asset.animations[0]
    bf = anim.binding_frame or 0
    for thr in [float(t) for t in argv[2:]]:
        hidden = vf < thr
        for b in range(nb):  # a hidden joint's subtree is held too (parents come before children)
            if parents[b] >= 0 and hidden[parents[b]]:
                hidden[b] = True
        rot = anim.rotations.copy()
        rot[:, hidden] = rot[bf : bf + 1, hidden]
        e2, ps2 = score(
            replace(asset, animations=[replace(anim, rotations=rot)]), truth, gt, frames
        )
        print(
            f"hold joints with visible < {thr}: {[names[b] for b in np.flatnonzero(hidden)]}\n"
            f"  point error {e2.mean():.3f} novel {ps2:.3f}"
        )
    return 0


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    raise SystemExit(main())
