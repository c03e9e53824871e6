"""The asset model: invariants checked on construction, posing through FK + LBS."""

import numpy as np
import pytest
import torch

from rigpapr_io.asset import Animation, PointCloud, RiggedPointAsset, Skeleton, Skin, static_asset
from rigpapr_io.errors import AssetError, RigPaprError
from rigpapr_io.synthetic import random_asset


def test_random_asset_is_valid_and_self_equal():
    a = random_asset()
    assert a.differences(a) == []
    assert a.num_points == 300 and a.num_joints == 12


def _numpy_pose(asset, frame, clip=0):
    """Independent float64 posing: quaternion -> matrix by hand, FK by loop, LBS by loop."""
    an = asset.clip(clip)
    sk = asset.skeleton

    def qm(q):
        w, x, y, z = q / np.linalg.norm(q)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    world = []
    for j in range(sk.num_joints):
        m = np.eye(4)
        m[:3, :3] = qm(an.rotations[frame, j].astype(np.float64)) * an.scales[frame, j]
        m[:3, 3] = an.translations[frame, j]
        world.append(m if sk.parents[j] < 0 else world[sk.parents[j]] @ m)
    skin = [w @ np.linalg.inv(bm) for w, bm in zip(world, sk.bind_matrices)]
    out = np.zeros((asset.num_points, 3))
    for i, p in enumerate(asset.points.positions.astype(np.float64)):
        for j, w in zip(asset.skin.joint_indices[i], asset.skin.joint_weights[i]):
            out[i] += w * (skin[j] @ np.r_[p, 1])[:3]
    return out


@pytest.mark.parametrize("k", [4, 8])
def test_pose_matches_independent_numpy(k):
    a = random_asset(n=80, k=k)
    for f in (0, 3):
        got = a.pose(f, clip=1)
        ref = _numpy_pose(a, f, clip=1)
        diag = np.linalg.norm(np.ptp(ref, 0))
        assert np.abs(got - ref).max() < 1e-5 * diag


def test_binding_frame_returns_canonical_exactly_and_fk_agrees():
    a = random_asset(n=50)
    sk = a.skeleton
    # a clip whose frame 2 is the bind pose: recover local rotations from the bind matrices
    bind = sk.bind_matrices
    local = np.stack(
        [
            bind[j] if sk.parents[j] < 0 else np.linalg.inv(bind[sk.parents[j]]) @ bind[j]
            for j in range(sk.num_joints)
        ]
    )
    from rigpapr_io.kinematics import matrix_to_quat

    q = matrix_to_quat(torch.tensor(local[:, :3, :3])).numpy().astype(np.float32)
    rot = np.repeat(a.animations[0].rotations[:1], 4, 0)
    rot[2] = q
    tr = np.repeat(local[None, :, :3, 3], 4, 0).astype(np.float32)
    anim = Animation("bound", 30, rot, tr, np.ones_like(tr), binding_frame=2)
    b = RiggedPointAsset(a.points, sk, a.skin, [anim])
    assert np.array_equal(b.pose(2), a.points.positions)
    # the same frame through the full FK + LBS path is the canonical cloud to float32 noise
    full = b._skin(b.skinning_matrices(2))
    assert np.abs(full - a.points.positions).max() < 1e-5 * np.linalg.norm(
        np.ptp(a.points.positions, 0)
    )


def test_pose_with_axis_angle_equals_clip_frame():
    a = random_asset(n=40)
    an = a.animations[0]
    got = a.pose_with(an.rotations[1], an.translations[1, 0])
    assert np.abs(got - a.pose(1)).max() < 1e-5
    from rigpapr_io.kinematics import quat_to_axis_angle

    aa = quat_to_axis_angle(torch.tensor(an.rotations[1], dtype=torch.float64)).numpy()
    assert np.abs(a.pose_with(aa, an.translations[1, 0]) - a.pose(1)).max() < 1e-5


def _skel(parents, b=None):
    b = len(parents)
    return dict(
        names=[f"j{i}" for i in range(b)],
        parents=parents,
        rest_translations=np.zeros((b, 3)),
        rest_rotations=[[1, 0, 0, 0]] * b,
        rest_scales=np.ones((b, 3)),
        bind_matrices=np.tile(np.eye(4), (b, 1, 1)),
    )


@pytest.mark.parametrize(
    "parents,msg",
    [
        ([-1, 0, -1], "exactly one root"),
        ([0, -1], "joint 0 must be the root"),
        ([-1, 2, 1], "parents must come before"),
    ],
)
def test_skeleton_invariants(parents, msg):
    with pytest.raises(AssetError, match=msg) as e:
        Skeleton(**_skel(parents))
    assert e.value.field == "skeleton.parents" and isinstance(e.value, RigPaprError)


def test_skeleton_rejects_duplicate_names_and_bad_quats():
    kw = _skel([-1, 0])
    kw["names"] = ["a", "a"]
    with pytest.raises(AssetError, match="unique"):
        Skeleton(**kw)
    kw = _skel([-1, 0])
    kw["rest_rotations"] = [[1, 0, 0, 0], [2, 0, 0, 0]]
    with pytest.raises(AssetError, match="unit length"):
        Skeleton(**kw)


def test_points_invariants():
    with pytest.raises(AssetError, match="points.positions: contains non-finite"):
        PointCloud([[0, 0, np.nan]], np.zeros((1, 2)), [0])
    with pytest.raises(AssetError, match=r"points.features: expected shape \[2, \*\]"):
        PointCloud(np.zeros((2, 3)), np.zeros((3, 2)), [0, 0])
    with pytest.raises(AssetError, match="points.positions: expected shape"):
        PointCloud(np.zeros((2, 2)), np.zeros((2, 2)), [0, 0])
    with pytest.raises(AssetError, match="no points"):
        PointCloud(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0))


def test_skin_invariants():
    with pytest.raises(AssetError, match="non-negative"):
        Skin([[0, 1]], [[1.5, -0.5]])
    with pytest.raises(AssetError, match="sum to 1"):
        Skin([[0, 1]], [[0.5, 0.4]])
    with pytest.raises(AssetError, match="sorted"):
        Skin([[0, 1]], [[0.4, 0.6]])
    s = Skin.from_dense(np.array([[0.1, 0.7, 0.2, 0.0]]), 3)
    assert s.joint_indices.tolist() == [[1, 2, 0]] and abs(float(s.joint_weights.sum()) - 1) < 1e-7


def test_asset_cross_checks():
    a = random_asset(n=20, b=4)
    with pytest.raises(AssetError, match="out of range"):
        RiggedPointAsset(a.points, Skeleton(**_skel([-1, 0])), a.skin)
    short = Animation(
        "short", 30, np.tile([1, 0, 0, 0], (2, 3, 1)), np.zeros((2, 3, 3)), np.ones((2, 3, 3))
    )
    with pytest.raises(AssetError, match="animates 3 joints; the skeleton has 4"):
        RiggedPointAsset(a.points, a.skeleton, a.skin, [short])
    with pytest.raises(AssetError, match="frame 9 outside"):
        a.pose(9)


def test_static_asset_poses_to_itself():
    a = random_asset(n=30)
    s = static_asset(a.points)
    assert np.array_equal(s.pose(0), a.points.positions)
    assert s.num_joints == 1 and s.skin.k == 1


def test_normalize_float32_keeps_ties_sorted_and_sums_to_one():
    from rigpapr_io.asset import normalize_float32

    rng = np.random.default_rng(3)
    w = -np.sort(-rng.random((200000, 8)), axis=1)
    w[:, 1] = w[:, 0]  # ties between the two largest weights everywhere
    w32 = normalize_float32(w)
    assert not np.any(w32[:, 1:] > w32[:, :-1])
    assert np.abs(w32.sum(1, dtype=np.float64) - 1).max() < 1e-6
    Skin(np.tile(np.arange(8), (len(w32), 1)), w32)  # passes the asset's own invariants
