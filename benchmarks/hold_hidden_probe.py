"""Counterfactual on a fit: the joints the driving camera cannot see held at the binding pose.

    python benchmarks/hold_hidden_probe.py FIT_DIR/asset.usdc FRAMES THRESHOLD [THRESHOLD ...]

For a fit of the first FRAMES frames of samples/fox (e.g. a `fit_probe.py --frames 9` output), prints the
fit's mean point error against the exact motion (oracle rig, as in fit_probe.py) and its novel-view PSNR, the
per-joint error of the worst joints with the share of their points attended (weight >= 0.05) at the binding
frame in the training view, then the same two numbers with every joint visible less than THRESHOLD (and its
subtree) held at the binding frame's local rotation. Results: benchmarks/fit_results.md ("Holding what the
camera cannot see").
"""
import sys, tempfile, json
from dataclasses import replace
from pathlib import Path
import numpy as np, torch
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks")); sys.path.insert(0, str(ROOT))
torch.set_num_threads(1)
from fit_probe import oracle_rig
from rigpapr_fit.evaluate.evaluate import clip_from_ground_truth, load_ground_truth
from rigpapr_fit.evaluate.metrics import image_metrics
from rigpapr_io.formats import load
from rigpapr_io.render.renderer import renderer_from_asset_state
sample = ROOT / "samples" / "fox"
asset = load(sys.argv[1]); frames = int(sys.argv[2])
cloud = load(sample / "cloud.usdc")
gt = load_ground_truth(sample)
with tempfile.TemporaryDirectory() as tmp:
    orc = oracle_rig(sample, cloud, Path(tmp))
truth = replace(orc, animations=[clip_from_ground_truth(gt, orc)])
ren = renderer_from_asset_state(asset.renderer).eval()
feats, infl = torch.as_tensor(asset.points.features), torch.as_tensor(asset.points.influence)
# visibility at the binding frame in the training view: points attended with weight >= 0.05 by some ray
P0 = torch.as_tensor(asset.pose(0))
cam = gt.camera
with torch.no_grad():
    o, d = cam.rays(dtype=torch.float32)
    r = ren.render_rays(P0, feats, infl, o, d)
idx = r.indices; w = r.weights
vis = np.zeros(len(P0), bool)
sel = (idx >= 0) & (w >= 0.05)
vis[idx[sel].numpy()] = True
dom = asset.skin.joint_indices[np.arange(len(P0)), asset.skin.joint_weights.argmax(1)]
names = asset.skeleton.names; B = len(names)
vf = np.array([vis[dom == b].mean() if (dom == b).any() else 1.0 for b in range(B)])
cnt = np.bincount(dom, minlength=B)
def score(a):
    rows = []
    for f in range(1, frames):
        x = a.pose(f)
        err = np.linalg.norm(x.astype(np.float64) - truth.pose(f, 0).astype(np.float64), axis=1)
        ps = []
        for k, (_, c, _) in enumerate(gt.novel):
            with torch.no_grad():
                img = ren.render_image(torch.as_tensor(x), feats, infl, c).rgb.clamp(0, 1)
            ps.append(image_metrics(img, torch.as_tensor(gt.novel_frame(k, f))).psnr)
        rows.append((err, np.mean(ps)))
    e = np.stack([r[0] for r in rows]); return e, np.mean([r[1] for r in rows])
e, ps = score(asset)
print("fit: point error %.3f novel %.3f" % (e.mean(), ps))
pj = np.array([e[:, dom == b].mean() if cnt[b] else 0 for b in range(B)])
for b in np.argsort(-pj)[:14]:
    print(f"  {names[b]:>14} n={cnt[b]:5d} visible={vf[b]:.2f} err={pj[b]:.2f}")
anim = asset.animations[0]
parents = asset.skeleton.parents
for thr in [float(t) for t in sys.argv[3:]]:
    hidden = vf < thr
    # a hidden joint's subtree is held too
    for b in range(B):
        if parents[b] >= 0 and hidden[parents[b]]:
            hidden[b] = True
    rot = anim.rotations.copy()
    bf = anim.binding_frame or 0
    rot[:, hidden] = rot[bf:bf + 1, hidden]
    a2 = replace(asset, animations=[replace(anim, rotations=rot)])
    e2, ps2 = score(a2)
    print(f"hold joints with visible < {thr}: {[names[b] for b in np.flatnonzero(hidden)]}\n  point error {e2.mean():.3f} novel {ps2:.3f}")
