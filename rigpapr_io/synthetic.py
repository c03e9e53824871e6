"""Small random assets for tests, benchmarks and validation scripts.

``random_asset`` builds a fully populated asset (non-trivial rest pose and bind, several clips,
renderer state, a camera, provenance) whose every field a writer must carry."""

from __future__ import annotations

import numpy as np
import torch

from .asset import (
    Animation,
    PointCloud,
    Provenance,
    RendererState,
    RiggedPointAsset,
    Skeleton,
    Skin,
)
from .camera import Camera
from .kinematics import axis_angle_to_quat, compose_trs, forward_kinematics


def random_asset(
    n: int = 300,
    k: int = 4,
    b: int = 12,
    frames: int = 5,
    d: int = 32,
    clips: int = 2,
    seed: int = 0,
    renderer: bool = True,
    colors: bool = True,
) -> RiggedPointAsset:
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(max(0, j - 3), j)) for j in range(1, b)]
    rest_t = rng.normal(size=(b, 3)).astype(np.float32)
    rest_t[0] = [0.1, 0.5, -0.2]
    rest_q = (
        axis_angle_to_quat(torch.tensor(rng.normal(size=(b, 3)) * 0.4)).numpy().astype(np.float32)
    )
    rest_q /= np.linalg.norm(rest_q, axis=1, keepdims=True)
    rest_s = np.ones((b, 3), np.float32)
    # bind = world of a slightly different pose than rest, so rest != bind
    bind_q = axis_angle_to_quat(torch.tensor(rng.normal(size=(b, 3)) * 0.3)).numpy()
    bind = forward_kinematics(
        parents, compose_trs(torch.tensor(rest_t, dtype=torch.float64), torch.tensor(bind_q))
    ).numpy()
    skel = Skeleton([f"joint_{j}" for j in range(b)], parents, rest_t, rest_q, rest_s, bind)
    pos = (rng.normal(size=(n, 3)) * [1.0, 2.0, 0.7]).astype(np.float32)
    pc = PointCloud(
        pos,
        rng.normal(size=(n, d)).astype(np.float32),
        rng.random(n).astype(np.float32),
        rng.random((n, 3)).astype(np.float32) if colors else None,
    )
    dense = rng.random((n, b)) ** 4
    skin = Skin.from_dense(dense, k)
    anims = []
    for c in range(clips):
        rot = (
            axis_angle_to_quat(torch.tensor(rng.normal(size=(frames, b, 3)) * 0.5))
            .numpy()
            .astype(np.float32)
        )
        rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
        root = (rest_t[0] + rng.normal(size=(frames, 3)) * 0.3).astype(np.float32)
        anims.append(
            Animation.from_rotations(f"clip{c}", 24.0 + c, skel, rot, root, binding_frame=None)
        )
    rs = None
    if renderer:
        rs = RendererState(
            {"preset": "test", "K": 8, "feature_dim": d},
            {
                "key.0.weight": rng.normal(size=(16, 8)).astype(np.float32),
                "key.0.bias": rng.normal(size=16).astype(np.float32),
                "value.0.weight": rng.normal(size=(3, d)).astype(np.float32),
            },
        )
    cam = Camera.from_fov(Camera.look_at([0.5, 1.0, 8.0], [0, 0, 0]), 64, 48, 0.9, name="driving")
    prov = Provenance(
        sources=[{"role": "test", "path": "none", "sha256": None}],
        settings={"seed": seed},
        metrics={"psnr": 30.5},
    )
    return RiggedPointAsset(pc, skel, skin, anims, rs, [cam], prov, name="test_asset")
