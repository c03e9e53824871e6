"""Auto-rig (rigpapr_fit.rig): proxy, skeleton, weights, file rigs, CLI."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from rigpapr_io.errors import FormatError, InputError
from rigpapr_fit.rig import (RigSettings, autorig, build_proxy, check_points, extract_skeleton, idw_transfer, preset,
                             read_rignet, rig_asset, transfer_rig, write_rignet)
from rigpapr_fit.rig.creatures import CREATURES, biped, quadruped, segment_distance
from rigpapr_fit.rig.metrics import chamfer, sample_bones, score_skeleton, score_skinning
from rigpapr_fit.rig.weights import bone_hops, bone_segments, heat_solve

FOX = "/work/shared/assets/Fox.glb"


@pytest.fixture(scope="module")
def close_legs():
    """A biped whose legs nearly touch, rigged once for several tests."""
    c = biped(stance=0.14)
    pts = c.sample(12000, noise=0.002, outliers=0.0, seed=5)
    return c, pts, autorig(pts, preset("quick").replace(grid=128))


# ----------------------------------------------------------------------------- proxy
@pytest.mark.parametrize("name,noise,outliers,gradient", [("quadruped", 0.005, 0.01, 0.0), ("biped", 0.003, 0.0, 3.0),
                                                          ("spider", 0.01, 0.02, 0.0)])
def test_proxy_is_watertight_one_component_and_close(name, noise, outliers, gradient):
    c = CREATURES[name]()
    pts = c.sample(15000, noise, outliers, seed=2, density_gradient=gradient)
    px = build_proxy(check_points(pts), RigSettings(grid=96))
    m = px.trimesh()
    assert m.is_watertight and m.is_winding_consistent
    assert len(m.split(only_watertight=False)) == 1
    assert m.volume > 0  # outward orientation
    # the surface is the creature's: mean |signed distance| of the proxy vertices, brute force
    err = np.abs(c.signed_distance(px.vertices)).mean() / c.diagonal
    assert err < 0.01 + noise, err
    # outliers were removed: uniform junk in the box lies far from the surface
    if outliers:
        sd = c.signed_distance(pts)
        far = sd > 0.05 * c.diagonal
        assert far.sum() > 10 and not px.inliers[far].any()


# ----------------------------------------------------------------------------- skeleton
@pytest.mark.parametrize("name", ["biped", "quadruped", "spider"])
def test_limb_counts_of_procedural_creatures(name):
    c = CREATURES[name]()
    pts = c.sample(15000, noise=0.004, outliers=0.005, seed=11)
    s = RigSettings()
    tree = extract_skeleton(build_proxy(check_points(pts), s), s)
    leaves = tree.leaves
    assert len(leaves) == c.num_limbs
    # every limb ends in exactly one leaf: a leaf lies near the far end of each limb
    limbs = sorted({cap.limb for cap in c.capsules if cap.limb})
    assert len(limbs) == c.num_limbs
    tips = {}
    for cap in c.capsules:
        if cap.limb:
            tips[cap.limb] = cap.b  # the last capsule of a limb ends at its tip
    for limb, tip in tips.items():
        d = np.linalg.norm(tree.positions[leaves] - tip, axis=1)
        assert d.min() < 0.12 * c.diagonal, (limb, d.min())
    # a tree, parents first, unique names, root at a junction (the tree's centre)
    assert tree.parents[0] == -1 and all(0 <= tree.parents[j] < j for j in range(1, tree.num_joints))
    assert len(set(tree.names)) == tree.num_joints
    assert np.sum(tree.parents == 0) >= 3


def test_num_bones_is_a_setting():
    c = quadruped()
    pts = c.sample(10000, noise=0.002, seed=1)
    px = build_proxy(check_points(pts), RigSettings(grid=96))
    for n in (20, 31, 45):
        tree = extract_skeleton(px, RigSettings(grid=96, num_bones=n))
        assert tree.num_joints - 1 == n
        assert len(tree.leaves) == 6  # splitting/merging never changes the topology


# ----------------------------------------------------------------------------- weights
def test_weights_normalized_no_leakage_between_close_legs(close_legs):
    c, pts, r = close_legs
    w = r.weights_dense
    assert r.num_limbs == 5
    assert w.shape == (len(pts), r.num_joints) and w.dtype == np.float32
    assert w.min() >= 0 and np.abs(w.astype(np.float64).sum(1) - 1).max() < 1e-5
    legs = {cap.limb: cap for cap in c.capsules if cap.limb.startswith("leg")}
    right, left = legs["leg_r"], legs["leg_l"]
    # joints inside the right leg (below the crotch) and points of the left leg below it
    jr = np.flatnonzero((segment_distance(r.joint_positions, right.a, right.b) < right.radius) & (r.joint_positions[:, 1] < 0.8))
    pl = (segment_distance(pts, left.a, left.b) < left.radius * 1.3) & (pts[:, 1] < 0.75)
    assert len(jr) >= 2 and pl.sum() > 500
    assert np.all(w[np.ix_(pl, jr)] == 0.0)
    # and the left leg's points do move with left-leg joints
    jl = np.flatnonzero((segment_distance(r.joint_positions, left.a, left.b) < left.radius) & (r.joint_positions[:, 1] < 0.8))
    assert w[np.ix_(pl, jl)].sum(1).mean() > 0.8
    # logits
    assert np.allclose(r.logits, np.log(w.astype(np.float64) + r.settings.logit_eps), atol=1e-6)
    lt = r.logits_tensor()
    assert tuple(lt.shape) == w.shape
    # leakage by distance (the measure of the auto-rig notes): no weight on bones > 0.25 diag away
    a, b, owner, _ = bone_segments(r.joint_positions, r.parents, leaf_tips=False)
    d = np.stack([segment_distance(pts, a[k], b[k]) for k in range(len(a))], 1)
    dj = np.full((len(pts), r.num_joints), np.inf)
    for k, o in enumerate(owner):
        dj[:, o] = np.minimum(dj[:, o], d[:, k])
    dj[:, r.leaves] = np.linalg.norm(pts[:, None] - r.joint_positions[r.leaves][None], axis=2)
    assert (w * (dj > 0.25 * c.diagonal)).sum(1).max() < 1e-3


def test_posing_one_leg_leaves_the_other_in_place(close_legs):
    from rigpapr_io.kinematics import axis_angle_to_quat
    import torch

    c, pts, r = close_legs
    asset = rig_asset(pts, r.settings, result=r)
    assert np.array_equal(asset.pose(0), asset.points.positions)  # the bind pose is the cloud
    legs = {cap.limb: cap for cap in c.capsules if cap.limb.startswith("leg")}
    jr = np.flatnonzero((segment_distance(r.joint_positions, legs["leg_r"].a, legs["leg_r"].b) < 0.07)
                        & (r.joint_positions[:, 1] < 0.8))
    top = jr[np.argmax(r.joint_positions[jr, 1])]
    rot = np.tile([1.0, 0, 0, 0], (r.num_joints, 1))
    rot[top] = axis_angle_to_quat(torch.tensor([0.0, 0.0, 0.6], dtype=torch.float64)).numpy()
    posed = asset.pose_with(rot)
    moved = np.linalg.norm(posed - asset.points.positions, axis=1)
    left = (segment_distance(pts, legs["leg_l"].a, legs["leg_l"].b) < 0.09) & (pts[:, 1] < 0.75)
    right_foot = (segment_distance(pts, legs["leg_r"].a, legs["leg_r"].b) < 0.09) & (pts[:, 1] < 0.3)
    assert moved[left].max() < 1e-5
    assert moved[right_foot].min() > 0.05


def test_heat_solve_matches_dense_twin():
    rng = np.random.default_rng(0)
    n, nb = 60, 3
    a = sp.random(n, n, density=0.1, random_state=1, data_rvs=lambda k: rng.random(k))
    a = a + a.T
    lap = sp.diags(np.asarray(a.sum(1)).ravel()) - a  # weak Laplacian: rows sum to 0
    mass = rng.uniform(0.5, 2.0, n)
    bone = rng.integers(0, nb, n)
    dist = rng.uniform(0.1, 1.0, n)
    w = heat_solve(lap, mass, bone, dist, nb, c=1.0)
    h = 1.0 / dist ** 2
    dense = lap.toarray() + np.diag(mass * h)
    rhs = np.zeros((n, nb))
    rhs[np.arange(n), bone] = mass * h
    ref = np.clip(np.linalg.solve(dense, rhs), 0, None)
    assert np.allclose(w, ref, atol=1e-10)
    assert np.allclose(ref.sum(1), 1.0, atol=1e-9)  # partition of unity of the heat system


def test_bone_hops():
    parents = np.array([-1, 0, 1, 0, 3])
    _, _, owner, ends = bone_segments(np.zeros((5, 3)) + np.arange(5)[:, None], parents, leaf_tips=False)
    h = bone_hops(ends)
    # bones: 0:(0-1) 1:(1-2) 2:(0-3) 3:(3-4)
    assert h[0, 1] == 1 and h[0, 2] == 1 and h[1, 3] == 3 and h[1, 2] == 2
    assert list(owner) == [0, 1, 0, 3]


def test_idw_transfer_exact_at_sources_and_matches_brute_force():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(500, 3))
    vals = rng.random((500, 7))
    vals /= vals.sum(1, keepdims=True)
    assert np.array_equal(idw_transfer(src, vals, src, k=6), vals)
    q = rng.normal(size=(200, 3))
    got = idw_transfer(src, vals, q, k=6, power=1.0)
    d = np.linalg.norm(q[:, None] - src[None], axis=2)
    idx = np.argsort(d, axis=1)[:, :6]
    wgt = 1.0 / np.take_along_axis(d, idx, 1)
    ref = np.einsum("nk,nkc->nc", wgt / wgt.sum(1, keepdims=True), vals[idx])
    assert np.allclose(got, ref, atol=1e-12)
    assert np.allclose(got.sum(1), 1.0)


def test_proxy_transfer_reproduces_weights_at_proxy_vertices():
    c = quadruped()
    pts = c.sample(8000, noise=0.002, seed=4)
    s = preset("quick").replace(weights_method="proxy")
    px = build_proxy(check_points(pts), s)
    tree = extract_skeleton(px, s)
    from rigpapr_fit.rig.weights import heat_weights, point_weights

    wv = heat_weights(px.vertices, tree.positions, tree.parents, px, s, faces=px.faces)
    at_vertices = point_weights(px.vertices, tree.positions, tree.parents, px, s)
    assert np.array_equal(at_vertices, wv)
    on_points = point_weights(pts, tree.positions, tree.parents, px, s)
    assert on_points.min() >= 0 and np.allclose(on_points.sum(1), 1.0)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("points,needle", [
    (np.zeros((0, 3)), "empty"),
    (np.random.default_rng(0).normal(size=(50, 3)), "too few"),
    (np.r_[np.random.default_rng(0).normal(size=(999, 3)), [[np.nan, 0, 0]]], "NaN"),
    (np.c_[np.random.default_rng(0).normal(size=(1000, 2)), np.zeros(1000)], "flat"),
    (np.zeros((1000, 2)), "[N, 3]"),
    (np.ones((1000, 3)), "coincide"),
])
def test_bad_input_is_refused_clearly(points, needle):
    with pytest.raises(InputError) as e:
        autorig(points)
    assert "points" in str(e.value) and needle in str(e.value)


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="RigSettings.weights_method"):
        RigSettings(weights_method="magic")
    with pytest.raises(InputError, match="rig preset"):
        preset("nope")


# ----------------------------------------------------------------------------- metrics
def test_metrics_against_brute_force():
    rng = np.random.default_rng(1)
    a, b = rng.random((40, 3)), rng.random((55, 3))
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    assert np.isclose(chamfer(a, b), 0.5 * (d.min(1).mean() + d.min(0).mean()))
    joints = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.0]])
    par = np.array([-1, 0, 1])
    samp = sample_bones(joints, par, 0.1)
    assert len(samp) == 1 + 11 + 11 and np.allclose(np.linalg.norm(np.diff(samp[1:12], axis=0), axis=1), 0.1)
    verts = np.array([[0, 0, 0], [2, 2, 2.0]])
    s = score_skeleton(joints, par, joints, par, verts)
    assert s.cd_j2j == 0 and s.cd_j2b == 0 and s.cd_b2b == 0 and s.leaves_matched == 1
    s2 = score_skeleton(joints + [0.2, 0, 0], par, joints, par, verts)  # shift 0.2 = 0.1 of the unit cube
    assert np.isclose(s2.cd_j2j, 0.1)
    w = rng.random((30, 4))
    w /= w.sum(1, keepdims=True)
    sk = score_skinning(w, w, matching=np.arange(4))
    assert sk.l1 == 0 and sk.precision == 1 and sk.recall == 1
    # a split joint maps back onto the one it came from
    w5 = np.c_[w[:, :3], 0.5 * w[:, 3], 0.5 * w[:, 3]]
    assert score_skinning(w5, w).l1 < 1e-12


# ----------------------------------------------------------------------------- file rigs
def test_rignet_roundtrip_and_errors(tmp_path):
    names = ["hips", "spine", "head", "leg_l"]
    parents = np.array([-1, 0, 1, 0])
    pos = np.array([[0, 1, 0], [0, 1.5, 0], [0, 2, 0], [0.2, 0.5, 0.0]])
    rng = np.random.default_rng(0)
    w = rng.random((20, 4))
    w /= w.sum(1, keepdims=True)
    p = write_rignet(tmp_path / "rig.txt", names, parents, pos, w, threshold=0.0)
    rig = read_rignet(p)
    assert rig.names == names and np.array_equal(rig.parents, parents)
    assert np.allclose(rig.positions, pos) and np.allclose(rig.weights, w, atol=1e-8)
    # order in the file does not matter: children before parents are reordered parents-first
    (tmp_path / "b.txt").write_text("joints c 0 2 0\njoints a 0 0 0\njoints b 0 1 0\nroot a\nhier b c\nhier a b\n")
    r2 = read_rignet(tmp_path / "b.txt")
    assert r2.names == ["a", "b", "c"] and list(r2.parents) == [-1, 0, 1] and r2.weights is None
    (tmp_path / "bad.txt").write_text("joints a 0 0 0\nroot a\nskin 0 zz 1.0\n")
    with pytest.raises(FormatError, match="unknown joint 'zz'"):
        read_rignet(tmp_path / "bad.txt")
    (tmp_path / "bad2.txt").write_text("joints a 0 0\n")
    with pytest.raises(FormatError, match="line 1"):
        read_rignet(tmp_path / "bad2.txt")


def test_bring_your_own_rig_from_gltf_transfers_artist_weights():
    import rigpapr_io
    from rigpapr_fit.rig.gltf_skin import read_gltf_skin
    from rigpapr_fit.rig.metrics import reference_from_gltf
    from rigpapr_fit.rig.rigfile import read_rig_file

    rig = read_rig_file(FOX)  # through rigpapr_io.load
    own = read_gltf_skin(FOX)  # the independent reader used for scoring
    order = [own.joint_names.index(n) for n in rig.names]
    assert np.allclose(rig.positions, own.joint_positions[order], atol=1e-3)
    # the file's own points: its weights exactly
    at_v = transfer_rig(rig, rig.vertices, RigSettings())
    assert np.allclose(at_v.weights_dense, rig.weights, atol=1e-6)
    # other points: k-NN IDW from the file's vertices; the dominant joint agrees with the artist's
    # barycentric weights on most of the (low-poly) surface
    ref = reference_from_gltf(FOX, 5000, noise=0.0, seed=0)
    res = transfer_rig(rig, ref.points, RigSettings())
    assert res.num_joints == 24
    w_ref = ref.weights[:, order]
    agree = np.mean(np.argmax(res.weights_dense, 1) == np.argmax(w_ref, 1))
    assert agree > 0.8, agree
    asset = rig_asset(ref.points, RigSettings(), result=res)
    assert asset.num_joints == 24 and asset.skeleton.names == rig.names
    assert np.allclose(asset.skeleton.bind_matrices[:, :3, 3], rig.positions, atol=1e-4)


# ----------------------------------------------------------------------------- CLI
def test_cli_rigs_an_asset_and_carries_its_data(tmp_path):
    import rigpapr_io
    from PIL import Image
    from rigpapr_io.asset import PointCloud, static_asset
    from rigpapr_fit.cli import main

    c = quadruped()
    pts = c.sample(6000, noise=0.002, seed=9).astype(np.float32)
    rng = np.random.default_rng(0)
    cloud = PointCloud(pts, rng.normal(size=(len(pts), 5)).astype(np.float32), rng.random(len(pts)).astype(np.float32))
    rigpapr_io.save(static_asset(cloud, name="quad"), tmp_path / "cloud.usdc")
    out = tmp_path / "rigged.glb"
    rc = main(["rig", str(tmp_path / "cloud.usdc"), "--out", str(out), "--preset", "quick", "--bones", "25",
               "--rignet", str(tmp_path / "rig.txt"), "--quiet"])
    assert rc == 0
    a = rigpapr_io.load(out)
    assert a.num_joints == 26 and a.num_points == len(pts)
    assert np.array_equal(a.points.features, cloud.features) and np.array_equal(a.points.influence, cloud.influence)
    assert a.name == "quad"
    img = np.asarray(Image.open(tmp_path / "rigged_rig.png"))
    assert img.shape[1] == 3 * img.shape[0] and (img < 100).any()
    rig = read_rignet(tmp_path / "rig.txt")
    assert rig.names == a.skeleton.names
    # a plain .npy cloud and a bad one
    np.save(tmp_path / "p.npy", pts)
    assert main(["rig", str(tmp_path / "p.npy"), "--out", str(tmp_path / "p.usdc"), "--preset", "quick",
                 "--rig", str(tmp_path / "rig.txt"), "--quiet"]) == 0
    assert rigpapr_io.load(tmp_path / "p.usdc").num_joints == 26
    np.save(tmp_path / "flat.npy", np.c_[pts[:, :2], np.zeros(len(pts))])
    assert main(["rig", str(tmp_path / "flat.npy"), "--out", str(tmp_path / "f.glb"), "--quiet"]) == 1
