"""rigpapr_fit.evaluate.rig_bound's two solvers (what benchmarks/rig_bound.py reports): the ceilings are
only right if they reach a pose (and weights) that exist."""

from __future__ import annotations

import numpy as np
import torch

from rigpapr_io.asset import Skeleton
from rigpapr_fit.evaluate.rig_bound import fit_pose, fit_pose_and_weights
from rigpapr_fit.fit.model import TorchRig

from fitkit import JOINTS, PARENTS, chain_points, chain_weights


def _rig():
    return TorchRig.from_skeleton(Skeleton.from_joint_positions(["r", "m", "t"], PARENTS, JOINTS))


def test_fit_pose_recovers_a_reachable_pose():
    torch.manual_seed(0)
    rig = _rig()
    p0 = torch.as_tensor(chain_points(300), dtype=torch.float32)
    w = torch.as_tensor(chain_weights(chain_points(300)), dtype=torch.float32)
    om_true = torch.tensor([[0.0, 0.0, 0.2], [0.3, 0.0, -0.4], [0.0, 0.5, 0.0]])
    rt_true = rig.base_t[0] + torch.tensor([0.2, -0.1, 0.05])
    with torch.no_grad():
        target = rig.deform(p0, w, om_true, rt_true)
    om, rt = fit_pose(
        rig, p0, w, target, torch.zeros(3, 3), rig.base_t[0].detach().clone(), iterations=1000
    )
    with torch.no_grad():
        err = (rig.deform(p0, w, om, rt) - target).norm(dim=1)
    moved = (target - p0).norm(dim=1).mean()
    assert (
        float(moved) > 0.1
        and float(err.mean()) < 1e-2 * float(moved)
        and float(err.max()) < 3e-2 * float(moved)
    )


def test_weights_reach_what_the_pose_alone_cannot():
    """Targets skinned with other weights than the rig's: the pose alone leaves an error, poses + one set of
    weights over several frames remove most of it (Phase 2's degrees of freedom)."""
    rig = _rig()
    pts = chain_points(300)
    p0 = torch.as_tensor(pts, dtype=torch.float32)
    w_rig = torch.as_tensor(chain_weights(pts), dtype=torch.float32)
    rng = np.random.default_rng(3)
    w_true = torch.softmax(
        torch.log(w_rig + 1e-3)
        + torch.as_tensor(rng.normal(0, 1.5, w_rig.shape), dtype=torch.float32),
        1,
    )
    poses = [
        torch.tensor([[0.0, 0.0, a], [0.0, 0.0, -1.5 * a], [0.0, 0.0, 2 * a]])
        for a in (0.3, -0.4, 0.6)
    ]
    with torch.no_grad():
        targets = [rig.deform(p0, w_true, om, rig.base_t[0]) for om in poses]
    oms, rts = [], []
    for x in targets:
        om, rt = fit_pose(
            rig, p0, w_rig, x, torch.zeros(3, 3), rig.base_t[0].detach().clone(), iterations=300
        )
        oms.append(om)
        rts.append(rt)
    with torch.no_grad():
        pose_err = np.mean(
            [
                float((rig.deform(p0, w_rig, o, r) - x).norm(dim=1).mean())
                for o, r, x in zip(oms, rts, targets)
            ]
        )
    om, rt, w = fit_pose_and_weights(rig, p0, w_rig, targets, oms, rts, iterations=600)
    with torch.no_grad():
        both_err = np.mean(
            [
                float((rig.deform(p0, w, om[i], rt[i]) - x).norm(dim=1).mean())
                for i, x in enumerate(targets)
            ]
        )
    assert torch.allclose(w.sum(1), torch.ones(len(w)), atol=1e-5)
    assert pose_err > 0.01 and both_err < 0.25 * pose_err, (pose_err, both_err)
