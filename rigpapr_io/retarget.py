"""Re-posing an asset with a clip taken from another rigged file, by joint names."""
from __future__ import annotations

import numpy as np

from .asset import Animation, RiggedPointAsset
from .errors import AssetError


def retarget_clip(source: RiggedPointAsset, target: RiggedPointAsset, clip: int | str = 0,
                  scale_root: bool = True) -> Animation:
    """Map ``source``'s clip onto ``target``'s skeleton by joint names.

    Matched joints take the source's local rotations; unmatched joints keep the target's rest
    rotation. The root translation follows the source's root motion relative to its own rest,
    scaled by the ratio of the skeletons' sizes when ``scale_root`` (so a walk covers the same
    number of strides). Joint translations and scales stay the target's rest values. This is exact
    when both skeletons share rest poses (e.g. a fit rigged with the subject's own skeleton)."""
    src = source.clip(clip)
    names = {n: i for i, n in enumerate(source.skeleton.names)}
    tsk = target.skeleton
    matched = [(j, names[n]) for j, n in enumerate(tsk.names) if n in names]
    if not matched:
        raise AssetError("skeleton.names", f"no joint names in common between the clip's skeleton "
                         f"({source.skeleton.names[:4]}...) and the target's ({tsk.names[:4]}...)")
    t = src.num_frames
    rot = np.broadcast_to(tsk.rest_rotations, (t,) + tsk.rest_rotations.shape).copy()
    for j, s in matched:
        rot[:, j] = src.rotations[:, s]
    root_src = names.get(tsk.names[0])
    root_t = np.broadcast_to(tsk.rest_translations[0], (t, 3)).astype(np.float64).copy()
    if root_src is not None:
        delta = src.translations[:, root_src].astype(np.float64) - source.skeleton.rest_translations[root_src]
        if scale_root:
            def size(sk):
                p = sk.bind_matrices[:, :3, 3]
                return float(np.linalg.norm(np.ptp(p, 0))) or 1.0
            delta *= size(tsk) / size(source.skeleton)
        root_t += delta
    return Animation.from_rotations(f"{src.name}", src.fps, tsk, rot, root_t, binding_frame=None)
