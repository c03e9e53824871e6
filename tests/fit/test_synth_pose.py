"""The glTF poser (rigpapr_fit.synth.gltf_pose) against independent evaluations."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation, Slerp

from rigpapr_io.errors import FormatError
from rigpapr_fit.synth import pose_gltf, quat_slerp
from rigpapr_fit.synth.gltf_pose import Material, sample_texture

from testkit import FOX, SIMPLE_SKIN as SIMPLE, write_gltf as _gltf


@pytest.fixture(scope="module")
def fox():
    return pose_gltf(FOX)


# ----------------------------------------------------------------------------- a tiny glTF builder
def _one_joint_file(
    path: Path, samplers: list[dict], channels: list[dict], extra_arrays=(), joint_node=None
):
    """A skinned triangle bound fully to one joint (node 1, child of node 0) plus given animation."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    joints = np.zeros((3, 4), np.uint16)
    weights = np.tile(np.array([1, 0, 0, 0], np.float32), (3, 1))
    ibm = np.eye(4, dtype=np.float32).T.ravel()
    arrays = [
        (pos, 5126, "VEC3"),
        (joints, 5123, "VEC4"),
        (weights, 5126, "VEC4"),
        (ibm, 5126, "MAT4"),
    ]
    arrays += list(extra_arrays)
    nodes = [
        {"children": [1]},
        joint_node or {"name": "j"},
        {"name": "skinned", "mesh": 0, "skin": 0, "translation": [100, 0, 0]},
    ]
    doc = {
        "scene": 0,
        "scenes": [{"nodes": [0, 2]}],
        "nodes": nodes,
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}
        ],
        "skins": [{"joints": [1], "inverseBindMatrices": 3}],
        "animations": [{"name": "clip", "samplers": samplers, "channels": channels}],
    }
    return _gltf(path, arrays, doc)


# ----------------------------------------------------------------------------- the Fox
def test_fox_structure(fox):
    assert fox.clip_names == ["Survey", "Walk", "Run"]
    assert fox.duration("Survey") == pytest.approx(3.4166667, abs=1e-6)
    assert fox.duration("Walk") == pytest.approx(0.7083333, abs=1e-6)
    assert fox.duration("Run") == pytest.approx(1.1583333, abs=1e-6)
    assert fox.bind_vertices.shape == (1728, 3) and fox.faces.shape == (576, 3)
    assert len(fox.joint_names) == 24 and fox.parents[0] == -1 and fox.parents_sorted
    assert fox.joint_names[:3] == ["_rootJoint", "b_Root_00", "b_Hip_01"]
    assert fox.texture.shape == (1024, 1024, 4)
    assert fox.uv.shape == (1728, 2) and fox.uv.min() >= 0 and fox.uv.max() <= 1
    assert fox.skin_joints.shape == (1728, 4) and fox.skin_weights.shape == (1728, 4)
    np.testing.assert_allclose(fox.skin_weights.sum(1), 1.0, atol=1e-12)
    assert fox.mesh_node_name == "fox"


def test_fox_rest_pose_is_bind_pose(fox):
    size = np.ptp(fox.bind_vertices, axis=0).max()
    err = np.abs(fox.skinned_vertices(None) - fox.bind_vertices).max()
    assert err <= 1e-5 * size, err


def test_fox_matches_project_kinematics(fox):
    """Independent twin: rigpapr_io.kinematics (torch, float64) FK + LBS from the poser's local TRS."""
    from rigpapr_io.kinematics import compose_trs, forward_kinematics, lbs, skinning_matrices

    t = 0.3  # between keys of Walk
    tr, q, s = fox.joint_local_trs("Walk", t)
    local = compose_trs(torch.tensor(tr), torch.tensor(q), torch.tensor(s))
    # the joints' non-joint ancestors (node "root") premultiply the root joint
    anc = fox.node_world("Walk", t)[fox.node_parents[fox.joint_nodes[0]]]
    local[0] = torch.tensor(anc) @ local[0]
    world = forward_kinematics(fox.parents, local)
    a = skinning_matrices(world, torch.tensor(fox.inverse_bind_matrices))
    ref = lbs(
        torch.tensor(fox.bind_vertices),
        torch.tensor(fox.skin_joints),
        torch.tensor(fox.skin_weights),
        a,
    ).numpy()
    got = fox.skinned_vertices("Walk", t)
    size = np.ptp(got, axis=0).max()
    assert np.abs(got - ref).max() <= 1e-10 * size
    np.testing.assert_allclose(
        fox.joint_world("Walk", t), world[:, :3, 3].numpy(), atol=1e-10 * size
    )
    # and the pose actually moved (the test would pass vacuously on a frozen pose)
    assert np.abs(got - fox.skinned_vertices("Walk", 0.0)).max() > 0.01 * size


def test_fox_linear_sampling_between_keys(fox):
    """A rotation channel of Walk sampled between keys equals scipy's Slerp of the two keys."""
    ch = next(c for c in fox.channels("Walk") if c.path == "rotation" and len(c.times) > 3)
    k = 2
    t = ch.times[k] + 0.37 * (ch.times[k + 1] - ch.times[k])
    xyzw = ch.values[[k, k + 1]][:, [1, 2, 3, 0]]
    ref = Slerp(ch.times[[k, k + 1]], Rotation.from_quat(xyzw))([t]).as_matrix()[0]
    from rigpapr_fit.synth.gltf_pose import quat_to_matrix

    np.testing.assert_allclose(quat_to_matrix(ch.sample(t)), ref, atol=1e-12)
    # clamped at both ends
    np.testing.assert_allclose(
        ch.sample(-5.0), ch.values[0] / np.linalg.norm(ch.values[0]), atol=1e-15
    )
    np.testing.assert_allclose(
        ch.sample(99.0), ch.values[-1] / np.linalg.norm(ch.values[-1]), atol=1e-15
    )


def test_quat_slerp_against_scipy():
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = Rotation.random(2, random_state=rng)
        s = rng.random()
        q = r.as_quat()[:, [3, 0, 1, 2]]  # wxyz
        ref = Slerp([0, 1], r)([s]).as_matrix()[0]
        from rigpapr_fit.synth.gltf_pose import quat_to_matrix

        got = quat_slerp(q[0], q[1], s)
        np.testing.assert_allclose(quat_to_matrix(got), ref, atol=1e-12)
        # shortest arc: the sign of the second key does not matter
        np.testing.assert_allclose(quat_to_matrix(quat_slerp(q[0], -q[1], s)), ref, atol=1e-12)


# ----------------------------------------------------------------------------- SimpleSkin
def _simple_expected(v, w, angle):
    """SimpleSkin by hand: joint 0 world T(0,1,0), joint 1 world T(0,1,0) Rz(angle); both IBMs T(-0.5,-1,0)."""
    c, s = math.cos(angle), math.sin(angle)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    a0 = v - [0.5, 0.0, 0.0]
    a1 = (v - [0.5, 1.0, 0.0]) @ rz.T + [0.0, 1.0, 0.0]
    return w[:, :1] * a0 + w[:, 1:2] * a1


def test_simple_skin_poses_as_expected():
    p = pose_gltf(SIMPLE)
    assert p.clip_names == ["animation_0"] and p.duration("animation_0") == pytest.approx(5.5)
    assert p.joint_names == ["joint_0", "joint_1"] and list(p.parents) == [-1, 0]
    v, w = p.bind_vertices, p.skin_weights
    np.testing.assert_allclose(p.skinned_vertices(None), _simple_expected(v, w, 0.0), atol=1e-12)
    # at a key (t = 1.0: quaternion (0, 0, 0.707, 0.707) xyzw, i.e. 90 degrees about +z)
    np.testing.assert_allclose(
        p.skinned_vertices("animation_0", 1.0), _simple_expected(v, w, math.pi / 2), atol=1e-6
    )
    # tip vertex (0, 2, 0) fully on joint 1 goes to (-1, 0.5, 0)
    np.testing.assert_allclose(
        p.skinned_vertices("animation_0", 1.0)[8], [-1.0, 0.5, 0.0], atol=1e-6
    )
    # between keys 0 (identity) and 0.5 s (stored as (0, 0, 0.383, 0.924) xyzw): slerp halfway by hand
    theta1 = 2.0 * math.atan2(np.float32(0.383), np.float32(0.924))
    got = p.skinned_vertices("animation_0", 0.25)
    np.testing.assert_allclose(got, _simple_expected(v, w, theta1 / 2), atol=1e-6)
    # joint world positions: both at (0, 1, 0) whatever the rotation
    np.testing.assert_allclose(
        p.joint_world("animation_0", 0.25), [[0, 1, 0], [0, 1, 0]], atol=1e-12
    )


# ----------------------------------------------------------------------------- interpolation modes
def test_step_cubicspline_linear_channels(tmp_path):
    times = np.array([0.0, 1.0, 3.0], np.float32)
    # CUBICSPLINE translation: per key (in-tangent, value, out-tangent); equal in/out tangents = C1 Hermite
    vals = np.array([[0, 0, 0], [1, 2, 3], [4, -1, 0.5]], np.float32)
    tang = np.array([[1, 0, -1], [0.5, 2, 0], [-3, 1, 1]], np.float32)
    cubic = np.stack([tang, vals, tang], axis=1).reshape(-1, 3)
    # STEP rotation, LINEAR scale
    rots = (
        Rotation.from_rotvec([[0, 0, 0], [0, 1.0, 0], [0.5, 0, 0]]).as_quat().astype(np.float32)
    )  # xyzw
    scales = np.array([[1, 1, 1], [2, 1, 1], [1, 3, 1]], np.float32)
    extra = [
        (times, 5126, "SCALAR"),
        (cubic, 5126, "VEC3"),
        (rots, 5126, "VEC4"),
        (scales, 5126, "VEC3"),
    ]
    path = _one_joint_file(
        tmp_path / "modes.gltf",
        samplers=[
            {"input": 4, "output": 5, "interpolation": "CUBICSPLINE"},
            {"input": 4, "output": 6, "interpolation": "STEP"},
            {"input": 4, "output": 7, "interpolation": "LINEAR"},
        ],
        channels=[
            {"sampler": 0, "target": {"node": 1, "path": "translation"}},
            {"sampler": 1, "target": {"node": 1, "path": "rotation"}},
            {"sampler": 2, "target": {"node": 1, "path": "scale"}},
        ],
        extra_arrays=extra,
    )
    p = pose_gltf(path)
    herm = CubicHermiteSpline(
        times.astype(np.float64), vals.astype(np.float64), tang.astype(np.float64)
    )
    for t in (0.0, 0.3, 1.0, 1.7, 2.9, 3.0):
        tr, q, s = p.joint_local_trs("clip", t)
        np.testing.assert_allclose(tr[0], herm(t), atol=1e-6)
        k = min(int(np.searchsorted(times, t, side="right") - 1), 2)
        np.testing.assert_allclose(
            np.abs(q[0] @ rots[k][[3, 0, 1, 2]]), 1.0, atol=1e-6
        )  # STEP: key k
        j = min(k, 1)
        a = (t - times[j]) / (times[j + 1] - times[j])
        np.testing.assert_allclose(s[0], (1 - a) * scales[j] + a * scales[j + 1], atol=1e-6)
    # clamped beyond the ends
    np.testing.assert_allclose(p.joint_local_trs("clip", -1.0)[0][0], vals[0], atol=1e-7)
    np.testing.assert_allclose(p.joint_local_trs("clip", 10.0)[0][0], vals[2], atol=1e-7)
    # skinning ignores the skinned mesh node's own translation (100, 0, 0)
    t = 1.7
    world = p.joint_world_matrices("clip", t)[0]
    ref = p.bind_vertices @ world[:3, :3].T + world[:3, 3]
    np.testing.assert_allclose(p.skinned_vertices("clip", t), ref, atol=1e-12)


def test_node_matrix_and_non_joint_ancestor(tmp_path):
    """A joint under a non-joint node with a 'matrix': the joint's world includes the ancestor's matrix."""
    times = np.array([0.0, 1.0], np.float32)
    tr = np.array([[0, 0, 0], [0, 2, 0]], np.float32)
    path = _one_joint_file(
        tmp_path / "m.gltf",
        samplers=[{"input": 4, "output": 5}],
        channels=[{"sampler": 0, "target": {"node": 1, "path": "translation"}}],
        extra_arrays=[(times, 5126, "SCALAR"), (tr, 5126, "VEC3")],
    )
    doc = json.loads(path.read_text())
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec([0, 0, math.pi / 2]).as_matrix()
    m[:3, 3] = [5, 0, 0]
    doc["nodes"][0]["matrix"] = m.T.ravel().tolist()  # column-major
    path.write_text(json.dumps(doc))
    p = pose_gltf(path)
    # at t = 0.5 the joint's local translation is (0, 1, 0); world = M @ T(0, 1, 0) -> (5 - 1, 0, 0)
    np.testing.assert_allclose(p.joint_world("clip", 0.5)[0], [4.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        p.skinned_vertices("clip", 0.5),
        (p.bind_vertices + [0, 1, 0]) @ m[:3, :3].T + m[:3, 3],
        atol=1e-12,
    )


# ----------------------------------------------------------------------------- texture lookup
def test_texture_bilinear_and_wrap():
    tex = np.zeros((2, 4, 4), np.float32)
    tex[..., 3] = 1
    tex[0, :, 0] = [0.0, 0.25, 0.5, 0.75]  # row 0 (top), red ramp
    tex[1, :, 0] = 1.0
    mat = Material(texture=tex)
    # texel centres: u = (i + 0.5) / W, v = (j + 0.5) / H, v down (row 0 at v < 0.5)
    got = sample_texture(
        mat, np.array([[0.125, 0.25], [0.375, 0.25], [0.25, 0.25], [0.125, 0.75], [0.125, 0.5]])
    )
    np.testing.assert_allclose(got[:, 0], [0.0, 0.25, 0.125, 1.0, 0.5], atol=1e-7)
    # REPEAT wraps u across the edge: u = 0 is halfway between texel 3 (0.75) and texel 0 (0.0)
    np.testing.assert_allclose(sample_texture(mat, np.array([[0.0, 0.25]]))[0, 0], 0.375, atol=1e-7)
    mat_c = Material(texture=tex, wrap_s=33071, wrap_t=33071)
    np.testing.assert_allclose(sample_texture(mat_c, np.array([[0.0, 0.25]]))[0, 0], 0.0, atol=1e-7)
    # mip level 1 is the 2x2 box average
    lv = mat.mip_levels()
    assert [x.shape[:2] for x in lv] == [(2, 4), (1, 2), (1, 1)]
    np.testing.assert_allclose(
        lv[1][0, :, 0], [(0 + 0.25 + 1 + 1) / 4, (0.5 + 0.75 + 1 + 1) / 4], atol=1e-7
    )


def test_fox_albedo_at_vertex_is_texel(fox):
    """At a triangle corner (barycentric one-hot) the albedo is the bilinear texture at that vertex's UV."""
    f = 100
    tex = fox.texture
    for k in range(3):
        b = np.zeros((1, 3))
        b[0, k] = 1
        got = fox.albedo(np.array([f]), b)[0]
        u, v = fox.uv[fox.faces[f, k]]
        x, y = u * tex.shape[1] - 0.5, v * tex.shape[0] - 0.5
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        ref = (
            (1 - fy) * ((1 - fx) * tex[y0, x0] + fx * tex[y0, x0 + 1])
            + fy * ((1 - fx) * tex[y0 + 1, x0] + fx * tex[y0 + 1, x0 + 1])
        )[:3]
        np.testing.assert_allclose(got, ref, atol=1e-6)


# ----------------------------------------------------------------------------- bad input
def test_bad_files(tmp_path):
    with pytest.raises(FormatError, match="does not exist"):
        pose_gltf(tmp_path / "nope.glb")
    (tmp_path / "x.obj").write_text("v 0 0 0")
    with pytest.raises(FormatError, match="glTF"):
        pose_gltf(tmp_path / "x.obj")
    (tmp_path / "garbage.glb").write_bytes(b"not a glb at all")
    with pytest.raises(FormatError, match="garbage.glb"):
        pose_gltf(tmp_path / "garbage.glb")
    # a mesh without a skin
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    unskinned = _gltf(
        tmp_path / "static.gltf",
        [(pos, 5126, "VEC3")],
        {
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        },
    )
    with pytest.raises(FormatError, match="not a skinned glTF"):
        pose_gltf(unskinned)


def test_unknown_clip_lists_available(fox):
    with pytest.raises(FormatError, match="available: Survey, Walk, Run"):
        fox.skinned_vertices("Gallop", 0.0)


def test_normalized_weights_sparse_positions_and_required_extensions(tmp_path):
    """Engine-style files: WEIGHTS_0 as normalized ubyte, POSITION with a sparse override."""
    times = np.array([0.0, 1.0], np.float32)
    tr = np.array([[0, 0, 0], [0, 2, 0]], np.float32)
    w8 = np.tile(np.array([255, 0, 0, 0], np.uint8), (3, 1))
    sp_idx = np.array([2], np.uint16)
    sp_val = np.array([[0, 5, 0]], np.float32)
    path = _one_joint_file(
        tmp_path / "q.gltf",
        samplers=[{"input": 4, "output": 5}],
        channels=[{"sampler": 0, "target": {"node": 1, "path": "translation"}}],
        extra_arrays=[
            (times, 5126, "SCALAR"),
            (tr, 5126, "VEC3"),
            (w8, 5121, "VEC4"),
            (sp_idx, 5123, "SCALAR"),
            (sp_val, 5126, "VEC3"),
        ],
    )
    doc = json.loads(path.read_text())
    doc["accessors"][6]["normalized"] = True
    doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"] = 6
    doc["accessors"][0]["sparse"] = {
        "count": 1,
        "indices": {"bufferView": 7, "componentType": 5123},
        "values": {"bufferView": 8},
    }
    path.write_text(json.dumps(doc))
    p = pose_gltf(path)
    np.testing.assert_allclose(p.skin_weights[:, 0], 1.0)
    np.testing.assert_allclose(p.bind_vertices, [[0, 0, 0], [1, 0, 0], [0, 5, 0]])
    np.testing.assert_allclose(
        p.skinned_vertices("clip", 0.25), p.bind_vertices + [0, 0.5, 0], atol=1e-12
    )
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    path.write_text(json.dumps(doc))
    with pytest.raises(FormatError, match="KHR_draco_mesh_compression"):
        pose_gltf(path)
