"""Depth I/O, validation, corruption, and the per-bone PnP substitute."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rigpapr_fit.priors.depth import (
    DepthCorruption,
    corrupt_depth,
    load_depth_sequence,
    pnp_depth_prior,
    read_depth,
    splat_depth,
    validate_depth,
    write_depth,
)
from rigpapr_io.camera import Camera
from rigpapr_io.errors import FormatError, InputError


@pytest.mark.parametrize("suffix", [".exr", ".npy"])
def test_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(0)
    d = (rng.random((9, 13)) * 5 + 1).astype(np.float32)
    d[2, 3] = 0.0  # no surface
    write_depth(tmp_path / f"a{suffix}", d)
    back = read_depth(tmp_path / f"a{suffix}")
    np.testing.assert_array_equal(back, d)  # bit-exact float32, 0 kept as "no surface"


def test_exr_inf_and_nan_are_no_surface(tmp_path):
    import OpenEXR

    d = np.array([[1.0, np.inf], [np.nan, -2.0]], np.float32)
    with OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"depth": d}
    ) as f:
        f.write(str(tmp_path / "x.exr"))
    np.testing.assert_array_equal(read_depth(tmp_path / "x.exr"), [[1.0, 0.0], [0.0, 0.0]])
    with OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
        {"RGB": np.ones((2, 2, 3), np.float32)},
    ) as f:
        f.write(str(tmp_path / "rgb.exr"))
    with pytest.raises(FormatError, match="rgb.exr"):
        read_depth(tmp_path / "rgb.exr")


def test_sequence_and_validation(tmp_path):
    d = np.ones((3, 6, 8), np.float32) * 2
    for i in range(3):
        write_depth(tmp_path / f"{i:04d}.exr", d[i])
    masks = np.zeros((3, 6, 8), bool)
    masks[:, 1:5, 2:6] = True
    out = load_depth_sequence(tmp_path, num_frames=3, size=(8, 6), masks=masks)
    np.testing.assert_array_equal(out, d)
    with pytest.raises(InputError, match="3 depth maps for 4"):
        load_depth_sequence(tmp_path, num_frames=4)
    with pytest.raises(InputError, match="8x6"):
        load_depth_sequence(tmp_path, size=(8, 8))
    bad = d.copy()
    bad[1, 1:5, 2:6] = np.nan
    with pytest.raises(InputError, match="frame 1"):
        validate_depth(np.where(np.isfinite(bad), bad, 0), masks=masks)
    with pytest.raises(FormatError, match="does not exist"):
        load_depth_sequence(tmp_path / "nope")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(FormatError, match="unsupported"):
        read_depth(tmp_path / "x.txt")


def test_corruption_properties():
    t, h, w = 5, 40, 40
    d = np.zeros((t, h, w), np.float32)
    d[:, 10:30, 10:30] = 4.0
    fg = d > 0
    drift = corrupt_depth(d, settings=DepthCorruption(scale_drift=0.1, seed=1))
    ratio = drift[fg].reshape(t, -1) / 4.0
    assert np.allclose(ratio[0], 1.0) and np.allclose(
        ratio, ratio[:, :1], rtol=1e-6
    )  # one scale per frame
    assert np.std(ratio[:, 0]) > 0.02
    assert np.all(drift[~fg] == 0)
    noisy = corrupt_depth(d, settings=DepthCorruption(noise=0.01, seed=2))
    rel = noisy[fg] / 4.0 - 1.0
    assert 0.007 < rel.std() < 0.013
    edges = corrupt_depth(d, settings=DepthCorruption(edge_sigma=2.0))
    assert np.allclose(
        edges[:, 20, 20], 4.0, atol=1e-4
    )  # interior far from the silhouette unchanged
    assert np.all(edges[:, 10, 20] > 4.3)  # silhouette pixels pulled towards the background (6.0)
    assert np.all(edges[~fg] == 0)
    np.testing.assert_array_equal(corrupt_depth(d, settings=DepthCorruption.preset("exact")), d)


def _chain_case(t_len=5, seed=0):
    """Three bones in a chain, points around each, a camera; GT per-frame skinning matrices."""
    rng = np.random.default_rng(seed)
    joints = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.2, 0.0]])
    parents = np.array([-1, 0, 1])
    bind = np.tile(np.eye(4), (3, 1, 1))
    bind[:, :3, 3] = joints
    pts, owner = [], []
    for b in range(3):
        p = joints[b] + np.array([0.5, 0, 0]) + rng.normal(size=(120, 3)) * [0.3, 0.15, 0.15]
        pts.append(p)
        owner += [b] * 120
    pts = np.concatenate(pts)
    owner = np.array(owner)
    ji = np.stack([owner, np.clip(owner + 1, 0, 2)], 1)
    jw = np.stack([np.ones(len(pts)), np.zeros(len(pts))], 1)
    # GT motion: FK of small local rotations + root translation
    A = np.tile(np.eye(4), (t_len, 3, 1, 1))
    for t in range(1, t_len):
        local = []
        for b in range(3):
            m = np.eye(4)
            m[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.08 * t).as_matrix()
            m[:3, 3] = (
                joints[b]
                - (joints[parents[b]] if b else 0)
                + (np.array([0.05 * t, 0.02 * t, 0.1 * t]) if b == 0 else 0)
            )
            local.append(m)
        world = [local[0]]
        for b in (1, 2):
            world.append(world[parents[b]] @ local[b])
        A[t] = np.stack(world) @ np.linalg.inv(bind)
    cam = Camera.from_fov(Camera.look_at([1.2, 1.5, 6.0], [1.2, 0.0, 0.0]), 160, 120, 0.8)
    x_t = np.stack(
        [
            np.einsum("nij,nj->ni", A[t][owner][:, :3, :3], pts) + A[t][owner][:, :3, 3]
            for t in range(t_len)
        ]
    )
    uv = np.stack([cam.project(x_t[t])[0] for t in range(t_len)])
    return pts, ji, jw, parents, bind, A, cam, uv, x_t


def test_pnp_recovers_articulated_motion_and_depth():
    pts, ji, jw, parents, bind, A, cam, uv, x_t = _chain_case()
    m = np.arange(0, len(pts), 2)  # track every other point
    rng = np.random.default_rng(5)
    tracks = uv[:, m] + rng.normal(size=uv[:, m].shape) * 0.2
    tracks[3, :10] += 25.0  # a few gross outliers
    prior = pnp_depth_prior(pts, ji, jw, parents, bind, tracks, m, cam, depth_maps=True)
    z_gt = np.stack([cam.project(x_t[t])[1] for t in range(len(A))])
    z_est = np.stack([cam.project(prior.points[t])[1] for t in range(len(A))])
    err = np.abs(z_est - z_gt)
    z_keep = np.abs(z_gt[0][None] - z_gt)  # "no depth": keep the binding-frame depth
    assert np.median(err[1:]) < 0.1 * np.median(z_keep[1:])
    assert np.median(err[1:]) < 0.02
    np.testing.assert_allclose(prior.transforms[0], np.tile(np.eye(4), (3, 1, 1)))
    np.testing.assert_array_equal(prior.points[0], pts.astype(np.float32))
    assert prior.solved[1:].all()
    assert prior.depth.shape == (len(A), 120, 160)
    # the pseudo-depth map agrees with a z-buffer of the GT points
    gt_map = splat_depth(x_t[4], cam)
    both = (gt_map > 0) & (prior.depth[4] > 0)
    assert both.sum() > 100
    assert np.median(np.abs(gt_map[both] - prior.depth[4][both])) < 0.05
    np.testing.assert_allclose(prior.track_depth[:, :], z_est[:, m], rtol=1e-5)


def test_pnp_unobserved_bone_follows_chain():
    pts, ji, jw, parents, bind, A, cam, uv, x_t = _chain_case(t_len=3, seed=1)
    m = np.flatnonzero(ji[:, 0] != 2)  # bone 2 has no tracks at all
    prior = pnp_depth_prior(pts, ji, jw, parents, bind, uv[:, m], m, cam, depth_maps=False)
    assert not prior.solved[1:, 2].any() and prior.depth is None
    # its joint stays attached to its parent's motion
    j2 = np.append(bind[2, :3, 3], 1.0)
    for t in range(1, 3):
        np.testing.assert_allclose(
            prior.transforms[t, 2] @ j2, prior.transforms[t, 1] @ j2, atol=1e-3
        )


def test_pnp_bad_inputs():
    pts, ji, jw, parents, bind, A, cam, uv, x_t = _chain_case(t_len=2)
    with pytest.raises(InputError, match="point_ids"):
        pnp_depth_prior(pts, ji, jw, parents, bind, uv, np.arange(3), cam)
    with pytest.raises(InputError, match="tracks"):
        pnp_depth_prior(pts, ji, jw, parents, bind, uv[0], np.arange(len(pts)), cam)
    with pytest.raises(InputError, match="bind_matrices"):
        pnp_depth_prior(pts, ji, jw, parents, bind[:2], uv, np.arange(len(pts)), cam)
