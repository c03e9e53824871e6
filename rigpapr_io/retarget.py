"""Re-posing an asset with a clip taken from another rigged file, by joint names.

World-space delta retargeting: for every joint the two skeletons share by name, the clip's world
rotation *relative to a reference pose* is applied to the target joint's bind-pose world rotation.
It is therefore independent of how each rig orients its joints' local frames, and exact when the
reference pose of the source matches the target's bind pose (e.g. a fit bound at frame 0 of
``Walk``, re-posed with ``Run`` using ``Walk`` frame 0 as the reference)."""

from __future__ import annotations

import numpy as np
import torch

from .asset import Animation, RiggedPointAsset
from .errors import AssetError


def _world(asset: RiggedPointAsset, clip, frames) -> np.ndarray:
    return np.stack([asset.joint_world(f, clip) for f in frames])  # [T, B, 4, 4]


def _rot(m: np.ndarray) -> np.ndarray:
    """Rotation part of [..., 4, 4] matrices with any scale removed (column norms)."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def retarget_clip(
    source: RiggedPointAsset,
    target: RiggedPointAsset,
    clip: int | str = 0,
    reference: tuple | None = None,
    scale_root: bool = True,
) -> Animation:
    """Map ``source``'s clip onto ``target``'s skeleton by joint names.

    reference: ``(clip, frame)`` of ``source`` whose pose corresponds to ``target``'s bind pose;
    None uses the source's own bind pose. Matched joints follow the source's world-rotation change
    from that reference; unmatched joints keep their bind-pose rotation relative to their parent.
    The root moves by the source root's displacement from the reference, scaled by the ratio of the
    skeletons' sizes when ``scale_root``. Non-root translations stay the target's rest values."""
    from .kinematics import matrix_to_quat

    src = source.clip(clip)
    names = {n: i for i, n in enumerate(source.skeleton.names)}
    tsk = target.skeleton
    matched = {j: names[n] for j, n in enumerate(tsk.names) if n in names}
    if not matched:
        raise AssetError(
            "skeleton.names",
            f"no joint names in common between the clip's skeleton "
            f"({source.skeleton.names[:4]}...) and the target's ({tsk.names[:4]}...)",
        )
    t = src.num_frames
    w_src = _world(source, clip, range(t))
    if reference is None:
        w_ref = source.skeleton.bind_matrices
    else:
        w_ref = _world(source, reference[0], [int(reference[1])])[0]
    r_src, r_ref = _rot(w_src), _rot(w_ref)
    t_bind = tsk.bind_matrices
    r_tb = _rot(t_bind)
    parents = tsk.parents
    world = np.zeros((t, tsk.num_joints, 3, 3))
    local = np.zeros_like(world)
    for j in range(tsk.num_joints):
        p = parents[j]
        if j in matched:
            s = matched[j]
            world[:, j] = r_src[:, s] @ r_ref[s].T @ r_tb[j]
        elif p >= 0:
            world[:, j] = world[:, p] @ (r_tb[p].T @ r_tb[j])
        else:
            world[:, j] = r_tb[j]
        local[:, j] = world[:, j] if p < 0 else np.swapaxes(world[:, p], -1, -2) @ world[:, j]
    quats = matrix_to_quat(torch.as_tensor(local)).numpy().astype(np.float32)

    root_t = np.broadcast_to(tsk.rest_translations[0].astype(np.float64), (t, 3)).copy()
    s0 = matched.get(0, 0)
    delta = w_src[:, s0, :3, 3] - w_ref[s0, :3, 3]
    if scale_root:

        def size(sk):
            return float(np.linalg.norm(np.ptp(sk.bind_matrices[:, :3, 3], 0))) or 1.0

        delta = delta * (size(tsk) / size(source.skeleton))
    root_t += delta
    return Animation.from_rotations(src.name, src.fps, tsk, quats, root_t, binding_frame=None)
