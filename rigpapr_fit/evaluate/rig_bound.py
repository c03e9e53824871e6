"""How much of a known 3D motion a rig can express: the rig's best pose (and weights) against target points.

An oracle for measuring a rig's ceiling (``benchmarks/rig_bound.py``): it knows the true point positions
and fits the rig to them by least squares in 3D, with no images. ``fit_pose`` finds one frame's pose
(Phase 1's degrees of freedom), ``fit_pose_and_weights`` all frames' poses with one set of per-point
weights (Phase 2's: softmax of logits). Adam with step-wise learning-rate decay, float32 or float64 as
the inputs are.
"""

from __future__ import annotations

import torch

__all__ = ["fit_pose", "fit_pose_and_weights"]


def fit_pose(rig, p0, w, target, omega, root, iterations=1500, lr=1e-2):
    """The pose (omega [B, 3], root [3]) minimising the mean squared distance of rig.deform(p0, w) to target."""
    omega = omega.clone().requires_grad_(True)
    root = root.clone().requires_grad_(True)
    opt = torch.optim.Adam([omega, root], lr=lr)
    for it in range(iterations):
        if it in (iterations * 7 // 15, iterations * 4 // 5):
            for g in opt.param_groups:
                g["lr"] *= 0.2
        opt.zero_grad(set_to_none=True)
        loss = (rig.deform(p0, w, omega, root) - target).square().sum(-1).mean()
        loss.backward()
        opt.step()
    return omega.detach(), root.detach()


def fit_pose_and_weights(rig, p0, w0, targets, omegas, roots, iterations=1500):
    """All frames' poses and one set of per-point weights (softmax of logits, Phase 2's parametrisation)."""
    om = torch.stack(omegas).clone().requires_grad_(True)
    rt = torch.stack(roots).clone().requires_grad_(True)
    logits = torch.log(w0 + 1e-4).clone().requires_grad_(True)
    opt = torch.optim.Adam([{"params": [om, rt], "lr": 2e-3}, {"params": [logits], "lr": 2e-2}])
    for it in range(iterations):
        if it in (iterations * 8 // 15, iterations * 4 // 5):
            for g in opt.param_groups:
                g["lr"] *= 0.3
        opt.zero_grad(set_to_none=True)
        w = torch.softmax(logits, 1)
        loss = sum(
            (rig.deform(p0, w, om[i], rt[i]) - x).square().sum(-1).mean()
            for i, x in enumerate(targets)
        )
        loss.backward()
        opt.step()
    return om.detach(), rt.detach(), torch.softmax(logits.detach(), 1)
