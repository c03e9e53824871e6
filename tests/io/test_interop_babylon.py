"""Babylon.js (NullEngine + @babylonjs/loaders glTF 2.0, under Node) skins a written .glb as the
project does.

tools/node/babylon_skin.mjs loads the file the way an application would, plays an animation
group to a time, and reads back Babylon's own CPU skinning (``getPositionData(applySkeleton)``,
the bone matrices and influences the shader uses) in glTF coordinates. Compared here with
``asset.pose`` (frames) / ``pose_at_time`` (between keys), with the bones' world matrices against
``asset.joint_world``, and with a broken export that must fail.
"""

from __future__ import annotations


import numpy as np
import pytest

import interop_ref as R

from rigpapr_io import save  # noqa: E402
from rigpapr_io.asset import pose_at_time  # noqa: E402
from rigpapr_io.synthetic import random_asset  # noqa: E402

_WHY = R.node_available("@babylonjs/core", "@babylonjs/loaders")
pytestmark = pytest.mark.skipif(_WHY is not None, reason=str(_WHY))

REL_TOL = 1e-5  # of the asset's size (interchange.md: the numbers to hold)
POINT_LIST_DRAW_MODE = 3  # Babylon Material.PointListDrawMode


def _size(asset) -> float:
    p = asset.points.positions.astype(np.float64)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def _babylon(glb, clip, times):
    out = R.run_node("babylon_skin.mjs", glb, clip, *[repr(float(t)) for t in times])
    meshes = {m["name"]: m for m in out["meshes"]}
    return out, meshes


def _positions(mesh, t):
    return np.asarray(mesh["positions"][t], np.float64).reshape(-1, 3)


@pytest.fixture(scope="module", params=[4, 8], ids=["K4", "K8"])
def case(request, tmp_path_factory):
    k = request.param
    asset = random_asset(n=64, k=k, b=9, frames=5, clips=2, d=8, seed=10 + k)
    d = tmp_path_factory.mktemp(f"babylon{k}")
    glb = d / "a.glb"
    save(asset, glb)
    fps = asset.clip(0).fps
    times = [1 / fps, 3 / fps, 2.5 / fps]  # two key frames and a time between keys
    out, meshes = _babylon(glb, 0, times)
    return {
        "asset": asset,
        "glb": glb,
        "dir": d,
        "times": times,
        "out": out,
        "meshes": meshes,
        "k": k,
    }


def test_babylon_loads_skinned_meshes(case):
    a, m = case["asset"], case["meshes"]
    assert case["out"]["animationGroups"] == [c.name for c in a.animations]
    pts, prx = m[f"{a.name}_points"], m[f"{a.name}_proxy"]
    assert pts["hasSkeleton"] and prx["hasSkeleton"]
    assert pts["bones"] == prx["bones"] == a.num_joints
    assert pts["vertices"] == a.num_points and prx["vertices"] == 6 * a.num_points
    assert pts["fillMode"] == POINT_LIST_DRAW_MODE  # the POINTS primitive stays points...
    assert (
        pts["numBoneInfluencers"] == a.skin.k
    )  # ...and keeps all K influences (JOINTS_1/WEIGHTS_1)
    assert prx["numBoneInfluencers"] == 4
    assert (
        "matricesIndicesExtra" in pts["attributes"]
        if a.skin.k > 4
        else "matricesIndicesExtra" not in pts["attributes"]
    )


def test_babylon_points_match_asset_pose(case):
    a = case["asset"]
    tol = REL_TOL * _size(a)
    pts = case["meshes"][f"{a.name}_points"]
    refs = [a.pose(1), a.pose(3), pose_at_time(a, 0, case["times"][2])]
    for t, ref in enumerate(refs):
        err = np.abs(_positions(pts, t) - ref).max()
        assert err <= tol, (t, err, tol)
        assert np.abs(ref - a.points.positions).max() > 100 * tol  # the pose really moved


def test_babylon_proxy_matches(case):
    a = case["asset"]
    tol = REL_TOL * _size(a)
    prx = case["meshes"][f"{a.name}_proxy"]
    proxy = R.read_proxy(case["glb"])
    for t, f in enumerate((1, 3)):
        v = _positions(prx, t)
        assert np.abs(v - R.proxy_at(a, proxy, f)).max() <= tol
        if a.skin.k <= 4:  # the proxy carries every influence: its centroids are the skinned points
            assert np.abs(R.centroids(v) - a.pose(f)).max() <= tol


def test_babylon_bone_world_matches_joint_world(case):
    a = case["asset"]
    bw = case["out"]["boneWorld"]
    assert bw["names"] == a.skeleton.names
    for t, f in enumerate((1, 3)):
        got = (
            np.asarray(bw["matrices"][t], np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
        )  # column-major
        want = a.joint_world(f)
        err = np.abs(got - want).max()
        assert err <= REL_TOL * max(1.0, np.abs(want).max()), err


def test_babylon_second_clip(case):
    a = case["asset"]
    if case["k"] != 8:
        pytest.skip("one K is enough for the second clip")
    fps = a.clip(1).fps
    out, meshes = _babylon(case["glb"], 1, [2 / fps])
    err = np.abs(_positions(meshes[f"{a.name}_points"], 0) - a.pose(2, 1)).max()
    assert err <= REL_TOL * _size(a)


def test_babylon_catches_a_broken_export(case):
    a = case["asset"]
    tol = REL_TOL * _size(a)
    bad = case["dir"] / "broken.glb"
    R.corrupt_proxy_joints(case["glb"], bad)
    R.corrupt_point_joints(bad, bad)
    _, meshes = _babylon(bad, 0, case["times"][:1])
    err_pts = np.abs(_positions(meshes[f"{a.name}_points"], 0) - a.pose(1)).max()
    err_prx = np.abs(
        _positions(meshes[f"{a.name}_proxy"], 0) - R.proxy_at(a, R.read_proxy(case["glb"]), 1)
    ).max()
    assert err_pts > 1000 * tol and err_prx > 1000 * tol, (err_pts, err_prx)
