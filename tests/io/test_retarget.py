"""Retargeting by joint names, in world space relative to a reference pose."""

import numpy as np
import torch

from rigpapr_io.asset import RiggedPointAsset, Skeleton
from rigpapr_io.kinematics import axis_angle_to_quat
from rigpapr_io.retarget import retarget_clip
from rigpapr_io.synthetic import random_asset


def _rest_is_bind(a):
    """The same asset with a rest pose equal to its bind pose (as fits and rigs are written)."""
    sk = a.skeleton
    bind = sk.bind_matrices
    local = np.stack(
        [
            bind[j] if sk.parents[j] < 0 else np.linalg.inv(bind[sk.parents[j]]) @ bind[j]
            for j in range(sk.num_joints)
        ]
    )
    from rigpapr_io.kinematics import matrix_to_quat

    q = matrix_to_quat(torch.tensor(local[:, :3, :3])).numpy().astype(np.float32)
    skel = Skeleton(sk.names, sk.parents, local[:, :3, 3], q, np.ones((sk.num_joints, 3)), bind)
    return RiggedPointAsset(
        a.points, skel, a.skin, a.animations, a.renderer, a.cameras, a.provenance, a.name
    )


def test_retarget_onto_itself_reproduces_the_clip():
    a = _rest_is_bind(random_asset(n=60, b=6, frames=4))
    anim = retarget_clip(a, a, clip=1, scale_root=False)
    b = RiggedPointAsset(a.points, a.skeleton, a.skin, [anim])
    for f in range(4):
        assert np.abs(b.pose(f) - a.pose(f, 1)).max() < 1e-4


def test_retarget_ignores_how_local_frames_are_oriented():
    """Same bind pose in the world, differently oriented joint frames: identical posed points."""
    a = _rest_is_bind(random_asset(n=60, b=6, frames=4))
    sk = a.skeleton
    rng = np.random.default_rng(1)
    spin = axis_angle_to_quat(torch.tensor(rng.normal(size=(sk.num_joints, 3)))).numpy()
    bind2 = sk.bind_matrices.copy()
    from rigpapr_io.kinematics import quat_to_matrix

    bind2[:, :3, :3] = sk.bind_matrices[:, :3, :3] @ quat_to_matrix(torch.tensor(spin)).numpy()
    local2 = np.stack(
        [
            bind2[j] if sk.parents[j] < 0 else np.linalg.inv(bind2[sk.parents[j]]) @ bind2[j]
            for j in range(sk.num_joints)
        ]
    )
    from rigpapr_io.kinematics import matrix_to_quat

    q2 = matrix_to_quat(torch.tensor(local2[:, :3, :3])).numpy().astype(np.float32)
    sk2 = Skeleton(sk.names, sk.parents, local2[:, :3, 3], q2, np.ones((sk.num_joints, 3)), bind2)
    target = RiggedPointAsset(a.points, sk2, a.skin, [])
    anim = retarget_clip(a, target, clip=0, scale_root=False)
    moved = RiggedPointAsset(a.points, sk2, a.skin, [anim])
    for f in (1, 3):
        assert np.abs(moved.pose(f) - a.pose(f, 0)).max() < 1e-4


def test_reference_pose_maps_a_frame_to_the_bind_pose():
    a = _rest_is_bind(random_asset(n=40, b=5, frames=3))
    anim = retarget_clip(a, a, clip=0, reference=(0, 2), scale_root=False)
    b = RiggedPointAsset(a.points, a.skeleton, a.skin, [anim])
    # frame 2 of the source is the reference, so the target sits in its bind pose there
    assert np.abs(b.pose(2) - a.points.positions).max() < 1e-4
