"""USD (UsdSkel) writer / reader / validator: exact round trips, UsdSkel's own skinning vs our LBS,
UsdValidation, the mesh proxy, cameras through Gf.Camera, foreign files, bad input, atomic writes."""

import os
import warnings

import numpy as np
import pytest
import torch

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt  # noqa: E402

import rigpapr_io  # noqa: E402
from rigpapr_io import usd  # noqa: E402
from rigpapr_io.asset import (  # noqa: E402
    Animation,
    PointCloud,
    Provenance,
    RendererState,
    RiggedPointAsset,  # noqa: E402
    Skeleton,
    static_asset,
)
from rigpapr_io.camera import Camera  # noqa: E402
from rigpapr_io.errors import AssetError, FormatError, InputError  # noqa: E402
from rigpapr_io.kinematics import axis_angle_to_quat, compose_trs, forward_kinematics, lbs  # noqa: E402
from rigpapr_io.synthetic import random_asset  # noqa: E402

SUFFIXES = [".usdc", ".usda", ".usdz"]


def rich_asset(k=4, n=300, seed=1, binding=True, half_scales=False):
    """random_asset plus what a writer must carry beyond it: non-unit animated scales (half3 in USD),
    a clip whose frame 0 is the bind pose (bind = FK(rest) for that clip), integer renderer arrays,
    an off-centre non-square second camera, odd joint and clip names.

    half_scales: make every scale exactly representable in half precision (SkelAnimation stores half3
    scales, so only then can UsdSkel's own skinning match our LBS to float32 precision)."""
    a = random_asset(n=n, k=k, seed=seed, clips=2, frames=5)
    rng = np.random.default_rng(seed + 100)
    sk = a.skeleton
    b = sk.num_joints
    names = [f"j.{i} {'x' if i % 2 else '1st'}" for i in range(b)]
    names[3] = "j_2_1st"  # sanitises to the same identifier as names[2] ("j.2 1st"): made unique
    hq = (
        (lambda x: x.astype(np.float16).astype(np.float32))
        if half_scales
        else (lambda x: x.astype(np.float32))
    )
    skel = Skeleton(
        names,
        sk.parents,
        sk.rest_translations,
        sk.rest_rotations,
        hq(1 + 0.2 * rng.random((b, 3))),
        sk.bind_matrices,
    )
    anims = []
    for c in a.animations:
        sc = hq(1 + 0.1 * rng.normal(size=c.scales.shape))
        anims.append(Animation(c.name, c.fps, c.rotations, c.translations, sc, None))
    if binding:  # a "fit" clip: frame 0 is the rest pose and the bind is FK(rest)
        rest_world = skel.rest_world()
        skel = Skeleton(
            skel.names,
            skel.parents,
            skel.rest_translations,
            skel.rest_rotations,
            skel.rest_scales,
            rest_world,
        )
        t = 4
        rot = np.repeat(skel.rest_rotations[None], t, 0)
        rot[1:] = (
            axis_angle_to_quat(torch.tensor(rng.normal(size=(t - 1, b, 3)) * 0.4))
            .numpy()
            .astype(np.float32)
        )
        rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
        root = np.repeat(skel.rest_translations[:1], t, 0) + np.r_[
            [[0, 0, 0]], rng.normal(size=(t - 1, 3))
        ].astype(np.float32)
        anims.insert(
            0, Animation.from_rotations("fit: main", 30.0, skel, rot, root, binding_frame=0)
        )
    r = RendererState(
        {"preset": "test", "K": 8, "bg": [1.0, 1.0, 1.0], "nested": {"a": None}},
        {
            **a.renderer.weights,
            "idx.i64": np.arange(-3, 9, dtype=np.int64).reshape(3, 4),
            "mask.u8": rng.integers(0, 255, size=(7,), dtype=np.uint8),
            "step.i32": np.array(5, dtype=np.int32),
            "empty": np.zeros((0, 4), np.float32),
        },
    )
    cam2 = Camera(
        Camera.look_at([3.0, -1.0, 5.0], [0.2, 0.1, 0.0]),
        71.3,
        80.9,
        40.2,
        22.7,
        90,
        50,
        "side view",
        0.05,
        500.0,
    )
    return RiggedPointAsset(
        a.points,
        skel,
        a.skin,
        anims,
        r,
        [a.cameras[0], cam2],
        a.provenance,
        name="my asset",
        meters_per_unit=0.01,
    )


@pytest.fixture(scope="module")
def assets():
    """Scales not representable in half: the exact copies are needed for a bit-exact reload."""
    return {4: rich_asset(k=4), 8: rich_asset(k=8, seed=2)}


@pytest.fixture(scope="module")
def hassets():
    """Half-exact scales: UsdSkel sees exactly what we pose."""
    return {4: rich_asset(k=4, half_scales=True), 8: rich_asset(k=8, seed=2, half_scales=True)}


def diag(a):
    p = a.points.positions.astype(np.float64)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


# ----------------------------------------------------------------------------- independent UsdSkel evaluation
def usdskel_world(path, prim_path, anim_path, times):
    """UsdSkel's own skinning, written independently of rigpapr_io.usd.check: bind ``anim_path`` in the
    session layer, SkelQuery skinning transforms -> SkinningQuery.ComputeSkinnedPoints -> Skeleton world."""
    stage = Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim()
    skel_prim = next(p for p in Usd.PrimRange(root) if p.IsA(UsdSkel.Skeleton))
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        UsdSkel.BindingAPI(skel_prim).GetAnimationSourceRel().SetTargets([Sdf.Path(anim_path)])
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    skq = cache.GetSkelQuery(UsdSkel.Skeleton(skel_prim))
    sq = cache.GetSkinningQuery(stage.GetPrimAtPath(prim_path))
    out = []
    for t in times:
        tc = Usd.TimeCode(t)
        pts = UsdGeom.PointBased(stage.GetPrimAtPath(prim_path)).GetPointsAttr().Get(tc)
        assert sq.ComputeSkinnedPoints(skq.ComputeSkinningTransforms(tc), pts, tc)
        l2w = np.array(UsdGeom.Xformable(skel_prim).ComputeLocalToWorldTransform(tc))
        out.append(np.array(pts, dtype=np.float64) @ l2w[:3, :3] + l2w[3, :3])
    return np.stack(out)


def anim_prims(path):
    stage = Usd.Stage.Open(str(path))
    prims = [p for p in Usd.PrimRange(stage.GetDefaultPrim()) if p.IsA(UsdSkel.Animation)]
    return [
        str(p.GetPath())
        for p in sorted(prims, key=lambda p: p.GetAttribute("rigpapr:clipIndex").Get())
    ]


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("k", [4, 8])
@pytest.mark.parametrize("suffix", SUFFIXES)
def test_roundtrip_is_exact(tmp_path, assets, k, suffix):
    a = assets[k]
    p = usd.save(a, tmp_path / f"a{suffix}")
    res = usd.read(p)
    assert res.warnings == [] and not res.foreign
    b = res.asset
    assert a.differences(b) == []
    # the float32 payloads bit for bit (differences() already requires it; be explicit on the key ones)
    for x, y in [
        (a.points.positions, b.points.positions),
        (a.points.features, b.points.features),
        (a.points.influence, b.points.influence),
        (a.skin.joint_weights, b.skin.joint_weights),
    ]:
        assert x.dtype == y.dtype == np.float32 and x.tobytes() == y.tobytes()
    for ca, cb in zip(a.animations, b.animations):
        for f in ("rotations", "translations", "scales"):
            assert getattr(ca, f).tobytes() == getattr(cb, f).tobytes()
    for nm, w in a.renderer.weights.items():
        assert b.renderer.weights[nm].dtype == w.dtype and b.renderer.weights[nm].shape == w.shape
        assert b.renderer.weights[nm].tobytes() == w.tobytes()
    assert list(b.renderer.weights) == list(a.renderer.weights)
    assert b.renderer.settings == a.renderer.settings
    # what differences() does not look at
    assert [(c.name, c.near, c.far) for c in b.cameras] == [
        (c.name, c.near, c.far) for c in a.cameras
    ]
    assert (
        b.skeleton.names == a.skeleton.names and b.name == "my asset" and b.meters_per_unit == 0.01
    )
    assert [c.binding_frame for c in b.animations] == [0, None, None]


def test_usd_stores_what_the_issue_asks(tmp_path, assets):
    a = assets[8]
    p = usd.save(a, tmp_path / "a.usda")
    stage = Usd.Stage.Open(str(p))
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert (
        stage.GetTimeCodesPerSecond() == 30.0
        and stage.GetStartTimeCode() == 0
        and stage.GetEndTimeCode() == 3
    )
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root) and root.GetName() == "my_asset"
    skel = UsdSkel.Skeleton(root.GetChild("Skel"))
    assert np.array_equal(
        np.array(UsdGeom.Xformable(skel).ComputeLocalToWorldTransform(0)), np.eye(4)
    )
    toks = list(skel.GetJointsAttr().Get())
    assert toks[0] == "j_0_1st" and all(Sdf.Path.IsValidIdentifier(t.split("/")[-1]) for t in toks)
    assert len(set(toks)) == len(toks)
    # bindTransforms are the bind matrices transposed; restTransforms the local rest TRS (row vectors)
    bind = np.array(skel.GetBindTransformsAttr().Get())
    assert np.array_equal(bind, a.skeleton.bind_matrices.transpose(0, 2, 1))
    rest = np.array(skel.GetRestTransformsAttr().Get())
    sk = a.skeleton
    ref = compose_trs(
        torch.tensor(sk.rest_translations, dtype=torch.float64),
        torch.tensor(sk.rest_rotations, dtype=torch.float64),
        torch.tensor(sk.rest_scales, dtype=torch.float64),
    ).numpy()
    assert np.abs(rest - ref.transpose(0, 2, 1)).max() < 1e-12
    # the primary clip is bound; every clip authors all three arrays at every frame
    src = UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSourceRel().GetTargets()
    assert [str(x) for x in src] == [anim_prims(p)[0]]
    for ap, clip in zip(anim_prims(p), a.animations):
        an = UsdSkel.Animation(stage.GetPrimAtPath(ap))
        for attr in (an.GetTranslationsAttr(), an.GetRotationsAttr(), an.GetScalesAttr()):
            assert list(attr.GetTimeSamples()) == list(range(clip.num_frames))
        assert an.GetPrim().GetAttribute("rigpapr:fps").Get() == clip.fps
        q = np.array(an.GetRotationsAttr().Get(2))  # GfQuatf memory order is (x, y, z, w)
        assert np.array_equal(q[:, [3, 0, 1, 2]], clip.rotations[2])
    # points: features as ONE float[] primvar, elementSize D; influence scalar; widths constant; K influences
    cloud = root.GetChild("Cloud")
    pv = UsdGeom.PrimvarsAPI(cloud)
    f = pv.GetPrimvar("rigpapr:features")
    assert (
        f.GetElementSize() == 32 and f.GetInterpolation() == "vertex" and len(f.Get()) == 300 * 32
    )
    assert pv.GetPrimvar("rigpapr:influence").GetElementSize() == 1
    pts = UsdGeom.Points(cloud)
    assert pts.GetWidthsInterpolation() == "constant" and np.isclose(
        pts.GetWidthsAttr().Get()[0], 2 * a.points.radius
    )
    assert np.array_equal(np.array(pts.GetIdsAttr().Get()), np.arange(300))
    bnd = UsdSkel.BindingAPI(cloud)
    assert (
        bnd.GetJointIndicesPrimvar().GetElementSize()
        == bnd.GetJointWeightsPrimvar().GetElementSize()
        == 8
    )
    assert np.array_equal(np.array(bnd.GetGeomBindTransformAttr().Get()), np.eye(4))
    assert np.array_equal(np.array(pts.GetDisplayColorPrimvar().Get()), a.points.colors)
    # cameras: transform is cam_to_world transposed
    cam = stage.GetPrimAtPath("/Cameras/side_view")  # beside the SkelRoot, not inside the model
    m = np.array(UsdGeom.Camera(cam).ComputeLocalToWorldTransform(0))
    assert np.array_equal(m.T, a.cameras[1].cam_to_world)
    assert (
        root.GetChild("Renderer").GetAttribute("rigpapr:renderer:weightNames").Get()[0]
        == "key.0.weight"
    )


def test_static_minimal_asset_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    pc = PointCloud(rng.normal(size=(20, 3)), np.zeros((20, 0)), rng.random(20))
    a = static_asset(pc, name="0 cloud")
    for suffix in SUFFIXES:
        b = usd.load(usd.save(a, tmp_path / f"s{suffix}"))
        assert a.differences(b) == []
        assert b.points.colors is None and b.points.feature_dim == 0 and b.renderer is None
    # no clip at all, Z up
    c = RiggedPointAsset(pc, a.skeleton, a.skin, [], None, [], Provenance(), "noclip", up_axis="Z")
    d = usd.load(usd.save(c, tmp_path / "n.usdc"))
    assert c.differences(d) == [] and d.animations == []
    assert usd.validate(tmp_path / "n.usdc").ok


def test_registry_dispatches_to_usd(tmp_path, hassets):
    a = hassets[4]
    p = rigpapr_io.save(a, tmp_path / "r.usd")  # ".usd" is written as crate
    assert open(p, "rb").read(8) == b"PXR-USDC"
    assert a.differences(rigpapr_io.load(p)) == []
    rep = rigpapr_io.validate(p)
    assert rep.ok and rep.problems == [], [str(x) for x in rep.problems]


def test_validate_explains_half_precision_scales(tmp_path, assets):
    """Scales that half3 cannot hold: UsdSkel sees them rounded (~1e-3 relative). The validator proves the
    rest of the skinning right against the half-rounded pose and warns instead of failing."""
    a = assets[4]
    p = usd.save(a, tmp_path / "a.usdc")
    rep = usd.validate(p)
    assert rep.ok, [str(x) for x in rep.problems]
    assert rep.checks["usdskel_max_rel_error"] > 1e-5  # the honest figure against our exact LBS
    assert rep.checks["usdskel_max_rel_error_half_scales"] <= 1e-5
    assert rep.problems and all(
        x.severity == "warning" and "half3" in x.message for x in rep.problems
    )


# ----------------------------------------------------------------------------- UsdSkel vs our LBS
@pytest.mark.parametrize("k", [4, 8])
def test_usdskel_skinning_matches_asset_pose(tmp_path, hassets, k):
    a = hassets[k]
    p = usd.save(a, tmp_path / "a.usdc")
    dg = diag(a)
    for ci, ap in enumerate(anim_prims(p)):
        frames = list(range(a.animations[ci].num_frames))
        got = usdskel_world(p, "/my_asset/Cloud", ap, frames)
        for f in frames:
            err = np.abs(got[f] - a.pose(f, ci)).max() / dg
            assert err <= 1e-5, (ci, f, err)
    # the library's helper (used by validate) agrees with this independent evaluation
    helper = usd.usdskel_skinned_points(p, clip=1, frames=[0, 3])
    assert np.abs(helper - usdskel_world(p, "/my_asset/Cloud", anim_prims(p)[1], [0, 3])).max() == 0
    # the check is sharp: convention slips (bind not inverted; row/column vectors mixed) are far off
    good = a.skinning_matrices(2, 0)
    slips = [
        a.joint_world(2, 0) @ a.skeleton.bind_matrices,
        np.linalg.inv(a.skeleton.bind_matrices) @ a.joint_world(2, 0),
    ]
    ref = usdskel_world(p, "/my_asset/Cloud", anim_prims(p)[0], [2])[0]
    for m in [good] + slips:
        got = lbs(
            torch.tensor(a.points.positions, dtype=torch.float64),
            torch.tensor(a.skin.joint_indices),
            torch.tensor(a.skin.joint_weights),
            torch.tensor(m),
        ).numpy()
        err = np.abs(ref - got).max() / dg
        assert (err <= 1e-5) if m is good else (err > 1e-2), err


@pytest.mark.parametrize("k,suffix", [(4, ".usdc"), (8, ".usdc"), (8, ".usdz")])
def test_validate_reports_zero_errors_and_the_measured_error(tmp_path, hassets, k, suffix):
    p = usd.save(hassets[k], tmp_path / f"a{suffix}", mesh_proxy=True)
    stage = Usd.Stage.Open(str(p))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errs = [
        e for e in UsdValidation.ValidationContext(validators).Validate(stage) if not e.HasNoError()
    ]
    assert len(validators) >= 20 and errs == [], [e.GetMessage() for e in errs]
    rep = usd.validate(p)
    assert rep.ok and rep.problems == [], [str(x) for x in rep.problems]
    assert rep.checks["usd_validators"] == len(validators)
    assert 0 <= rep.checks["usdskel_max_rel_error"] <= 1e-5
    assert rep.checks["usdskel_frames_checked"] >= 3 * 3
    assert set(rep.checks["usdskel_max_rel_error_per_clip"]) == {
        c.name for c in hassets[k].animations
    }
    assert rep.checks["proxy_centroid_max_rel_error"] <= 1e-5


def test_validate_catches_a_wrong_skinning(tmp_path, hassets):
    """The numeric check is live: a binding frame that no longer reproduces the bind pose fails."""
    a = hassets[4]
    p = usd.save(a, tmp_path / "a.usda")
    stage = Usd.Stage.Open(str(p))
    # our LBS poses what the file says, so an edited frame stays self-consistent -- except the binding
    # frame, which must reproduce the bind pose: rotate one joint there
    an0 = UsdSkel.Animation(stage.GetPrimAtPath(anim_prims(p)[0]))
    r0 = np.array(an0.GetRotationsAttr().Get(0))
    r0[2] = [0.3, 0.0, 0.0, 0.9539392]
    an0.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(r0.astype(np.float32)), 0)
    bad = tmp_path / "bad.usda"
    stage.GetRootLayer().Export(str(bad))
    rep = usd.validate(bad)
    assert not rep.ok
    assert any("frame 0" in x.where and "UsdSkel" in x.message for x in rep.problems), [
        str(x) for x in rep.problems
    ]
    assert rep.checks["usdskel_max_rel_error"] > 1e-3


# ----------------------------------------------------------------------------- mesh proxy
@pytest.mark.parametrize("k", [4, 8])
def test_mesh_proxy_skinned_centroids_equal_skinned_points(tmp_path, hassets, k):
    a = hassets[k]
    p = usd.save(a, tmp_path / "a.usdc", mesh_proxy=True)
    stage = Usd.Stage.Open(str(p))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/my_asset/Proxy"))
    n = a.num_points
    assert (
        len(mesh.GetPointsAttr().Get()) == 6 * n
        and len(mesh.GetFaceVertexCountsAttr().Get()) == 8 * n
    )
    assert len(mesh.GetDisplayColorPrimvar().Get()) == 6 * n
    dg = diag(a)
    for ci, ap in enumerate(anim_prims(p)):
        frames = [0, a.animations[ci].num_frames - 1]
        got = usdskel_world(p, "/my_asset/Proxy", ap, frames).reshape(len(frames), n, 6, 3).mean(2)
        for i, f in enumerate(frames):
            assert np.abs(got[i] - a.pose(f, ci)).max() / dg <= 1e-5
    # the octahedra are closed, outward-facing, radius-sized
    v = np.array(mesh.GetPointsAttr().Get(), dtype=np.float64).reshape(n, 6, 3)
    assert np.allclose(
        np.linalg.norm(v - a.points.positions[:, None], axis=-1), a.points.radius, rtol=1e-5
    )
    tri = np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)[:8]
    pv = v[0]
    normals = np.cross(pv[tri[:, 1]] - pv[tri[:, 0]], pv[tri[:, 2]] - pv[tri[:, 0]])
    assert np.all(np.einsum("ij,ij->i", normals, pv[tri].mean(1) - a.points.positions[0]) > 0)
    # the reader ignores the proxy
    assert a.differences(usd.load(p)) == []


def test_top4_proxy_for_engines(tmp_path, hassets):
    a = hassets[8]
    p = usd.save(a, tmp_path / "a.usdc", preset="engine")
    stage = Usd.Stage.Open(str(p))
    b = UsdSkel.BindingAPI(stage.GetPrimAtPath("/my_asset/Proxy"))
    w = np.array(b.GetJointWeightsPrimvar().Get()).reshape(-1, 4)
    assert b.GetJointIndicesPrimvar().GetElementSize() == 4
    assert np.abs(w.astype(np.float64).sum(1) - 1).max() < 1e-6 and np.all(np.diff(w, axis=1) <= 0)
    rep = usd.validate(p)
    assert rep.ok  # top-4 centroids differ from the K=8 points: reported as a warning, not an error
    assert rep.checks["proxy_centroid_max_rel_error"] > 0


# ----------------------------------------------------------------------------- cameras
def test_camera_lens_projects_like_our_camera(tmp_path, assets):
    """Gf.Camera built from the written UsdGeom.Camera (its frustum) projects world points to the same
    pixels as Camera.project: an independent check of the focal/aperture/offset conversion."""
    a = assets[4]
    p = usd.save(a, tmp_path / "a.usdc", exact_copies=False)
    stage = Usd.Stage.Open(str(p))
    cams = [x for x in stage.Traverse() if x.IsA(UsdGeom.Camera)]
    assert len(cams) == 2
    pts = a.points.positions[:50].astype(np.float64)
    for prim, cam in zip(cams, a.cameras):
        gc = UsdGeom.Camera(prim).GetCamera(Usd.TimeCode.Default())
        fr = gc.frustum
        vp = fr.ComputeViewMatrix() * fr.ComputeProjectionMatrix()
        ndc = np.array([vp.Transform(Gf.Vec3d(*x)) for x in pts])
        # the USD window spans the aperture: map NDC to pixels (v down)
        u = (ndc[:, 0] + 1) / 2 * cam.width
        v = (1 - ndc[:, 1]) / 2 * cam.height
        uv, _ = cam.project(pts)
        assert np.abs(np.c_[u, v] - uv).max() < 1e-4 * cam.width
    # without the exact copies, the lens attributes alone recover the intrinsics to float32 precision
    b = usd.load(p)
    for c, d in zip(a.cameras, b.cameras):
        for k in ("fx", "fy", "cx", "cy"):
            assert abs(getattr(c, k) - getattr(d, k)) <= 1e-5 * max(1, abs(getattr(c, k)))
        assert np.array_equal(c.cam_to_world, d.cam_to_world) and (c.width, c.height) == (
            d.width,
            d.height,
        )


# ----------------------------------------------------------------------------- exact copies vs native edits
def test_native_edits_win_over_exact_copies_with_a_warning(tmp_path, assets):
    a = assets[4]
    p = usd.save(a, tmp_path / "a.usda")
    stage = Usd.Stage.Open(str(p))
    ap = anim_prims(p)[1]
    an = UsdSkel.Animation(stage.GetPrimAtPath(ap))
    s = np.array(an.GetScalesAttr().Get(1), dtype=np.float32)
    s[0] = [2.0, 2.0, 2.0]
    an.GetScalesAttr().Set(Vt.Vec3hArray.FromNumpy(s.astype(np.float16)), 1)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/my_asset/Skel"))
    rest = np.array(skel.GetRestTransformsAttr().Get())
    rest[2, 3, :3] += [0.5, 0.0, 0.0]  # moved joint 2 in a DCC (row-vector translation row)
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(rest))
    edited = tmp_path / "edited.usda"
    stage.GetRootLayer().Export(str(edited))
    res = usd.read(edited)
    assert any("scales differ" in w for w in res.warnings) and any(
        "restTransforms differ" in w for w in res.warnings
    )
    clip = res.asset.animations[1]
    assert np.array_equal(clip.scales[1, 0], [2, 2, 2])
    assert (
        np.abs(clip.scales[1, 1:] - a.animations[1].scales[1, 1:]).max() <= 1e-3 * 2
    )  # half precision
    assert (
        abs(res.asset.skeleton.rest_translations[2, 0] - a.skeleton.rest_translations[2, 0] - 0.5)
        < 1e-6
    )
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        usd.load(edited)
    assert sorted(str(w.message).split(": ", 1)[1][:40] for w in rec) == sorted(
        x[:40] for x in res.warnings
    )


def test_pure_usdskel_file_without_exact_copies(tmp_path, assets):
    a = assets[4]
    p = usd.save(a, tmp_path / "a.usdc", exact_copies=False)
    b = usd.load(p)
    diffs = a.differences(b)
    # only the natively-lossy fields may differ, and only by their type's precision
    lossy = (".scales:", "rest_rotations:", "rest_translations:", "rest_scales:")
    assert diffs and all(any(x in d for x in lossy) or d.startswith("camera[") for d in diffs), (
        diffs
    )
    for f in (0, 2):
        assert np.abs(b.pose(f, 1) - a.pose(f, 1)).max() / diag(a) < 2e-3


# ----------------------------------------------------------------------------- foreign files
def write_foreign(path):
    """A UsdSkel file as a DCC might write it: a Mesh, a Skeleton with its own transform, a per-prim
    joint order (skel:joints), a non-identity geomBindTransform, unsorted weights, a sparse animation
    whose time codes start at 101."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(25)
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Rig")
    UsdGeom.Xformable(skel).AddTransformOp().Set(
        Gf.Matrix4d().SetTranslate(Gf.Vec3d(1, 2, 3))
        * Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 1, 0), 30))
    )
    joints = ["hips", "hips/spine", "hips/spine/head", "hips/leg"]
    skel.CreateJointsAttr(joints)
    b = len(joints)
    rng = np.random.default_rng(5)
    par = [-1, 0, 1, 0]
    q = axis_angle_to_quat(torch.tensor(rng.normal(size=(b, 3)) * 0.3)).numpy()
    t = rng.normal(size=(b, 3))
    bind_col = forward_kinematics(par, compose_trs(torch.tensor(t), torch.tensor(q))).numpy()
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(bind_col.transpose(0, 2, 1).copy()))
    rest_col = bind_col.copy()
    rest_col[1:] = np.linalg.inv(bind_col[par[1:]]) @ bind_col[1:]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(rest_col.transpose(0, 2, 1).copy()))
    anim = UsdSkel.Animation.Define(stage, "/Char/Rig/Walk")
    anim.CreateJointsAttr(["hips", "hips/spine", "hips/spine/head"])  # sparse: leg not animated
    for f in range(3):
        qa = (
            axis_angle_to_quat(torch.tensor(rng.normal(size=(3, 3)) * 0.4))
            .numpy()
            .astype(np.float32)
        )
        anim.CreateRotationsAttr().Set(Vt.QuatfArray.FromNumpy(qa[:, [1, 2, 3, 0]].copy()), 101 + f)
        anim.CreateTranslationsAttr().Set(
            Vt.Vec3fArray.FromNumpy((t[:3] + 0.1 * f).astype(np.float32)), 101 + f
        )
        anim.CreateScalesAttr().Set(Vt.Vec3hArray.FromNumpy(np.ones((3, 3), np.float16)), 101 + f)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    pts = rng.normal(size=(40, 3)).astype(np.float32)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    mesh.CreateFaceVertexCountsAttr([3] * 13)
    mesh.CreateFaceVertexIndicesAttr(list(range(39)))
    bapi = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    bapi.CreateSkeletonRel().SetTargets([skel.GetPath()])
    bapi.CreateJointsAttr(["hips/leg", "hips", "hips/spine/head", "hips/spine"])  # local order
    idx = rng.integers(0, 4, size=(40, 2)).astype(np.int32)
    w = rng.random((40, 2)).astype(np.float32)
    w /= w.sum(1, keepdims=True)
    bapi.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray.FromNumpy(idx.ravel()))
    bapi.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(w.ravel()))
    bapi.CreateGeomBindTransformAttr(
        Gf.Matrix4d().SetScale(Gf.Vec3d(1.5, 1.5, 1.5))
        * Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 0.5, 0))
    )
    stage.GetRootLayer().Save()
    return path


def test_foreign_usdskel_file_loads_and_poses_like_usdskel(tmp_path):
    p = write_foreign(tmp_path / "dcc.usda")
    res = usd.read(p)
    a = res.asset
    assert (
        res.foreign and res.points_prim == "/Char/Body" and a.num_points == 40 and a.num_joints == 4
    )
    assert a.skeleton.names == ["hips", "spine", "head", "leg"] and list(a.skeleton.parents) == [
        -1,
        0,
        1,
        0,
    ]
    assert a.points.feature_dim == 0 and a.renderer is None and np.all(a.points.influence == 0)
    assert len(a.animations) == 1 and a.animations[0].num_frames == 3 and a.animations[0].fps == 25
    assert any("3 of 4 joints" in w for w in res.warnings)
    got = usdskel_world(p, "/Char/Body", "/Char/Rig/Walk", [101, 102, 103])
    dg = diag(a)
    for f in range(3):
        assert np.abs(got[f] - a.pose(f)).max() / dg < 1e-5, f
    rep = usd.validate(p)
    assert rep.ok and rep.checks["usdskel_max_rel_error"] < 1e-5, [str(x) for x in rep.problems]
    # and it converts into our own file exactly
    assert a.differences(usd.load(usd.save(a, tmp_path / "ours.usdc"))) == []


# ----------------------------------------------------------------------------- bad input
def edited_copy(src, dst, edit):
    stage = Usd.Stage.Open(str(src))
    edit(stage)
    stage.GetRootLayer().Export(str(dst))
    return dst


@pytest.fixture(scope="module")
def good_usda(tmp_path_factory, assets):
    return usd.save(assets[4], tmp_path_factory.mktemp("good") / "good.usda")


def _set_elsize(stage):
    UsdGeom.Primvar(
        stage.GetPrimAtPath("/my_asset/Cloud").GetAttribute("primvars:skel:jointWeights")
    ).SetElementSize(3)


def _feature_elsize(stage):
    UsdGeom.Primvar(
        stage.GetPrimAtPath("/my_asset/Cloud").GetAttribute("primvars:rigpapr:features")
    ).SetElementSize(31)


def _nan_point(stage):
    a = stage.GetPrimAtPath("/my_asset/Cloud").GetAttribute("points")
    p = np.array(a.Get())
    p[17, 1] = np.nan
    a.Set(Vt.Vec3fArray.FromNumpy(p))


def _no_skeleton(stage):
    stage.RemovePrim("/my_asset/Skel")


def _cycle(stage):
    j = stage.GetPrimAtPath("/my_asset/Skel").GetAttribute("joints")
    t = list(j.Get())
    j.Set([t[1], t[0]] + t[2:])  # a child listed before its parent


def _repeat_joint(stage):
    j = stage.GetPrimAtPath("/my_asset/Skel").GetAttribute("joints")
    t = list(j.Get())
    j.Set(t[:-1] + [t[0]])


def _fewer_anim_joints(stage):
    for p in Usd.PrimRange(stage.GetPrimAtPath("/my_asset")):
        if p.IsA(UsdSkel.Animation):
            an = UsdSkel.Animation(p)
            an.GetJointsAttr().Set(list(an.GetJointsAttr().Get())[:-1])
            for attr in (an.GetTranslationsAttr(), an.GetRotationsAttr(), an.GetScalesAttr()):
                for t in attr.GetTimeSamples():
                    v = list(attr.Get(t))[:-1]
                    attr.Set(type(attr.Get(t))(v), t)


def _missing_scales(stage):
    for p in Usd.PrimRange(stage.GetPrimAtPath("/my_asset")):
        if p.IsA(UsdSkel.Animation):
            p.RemoveProperty("scales")


def _missing_frame(stage):
    p = next(p for p in Usd.PrimRange(stage.GetPrimAtPath("/my_asset")) if p.IsA(UsdSkel.Animation))
    UsdSkel.Animation(p).GetTranslationsAttr().ClearAtTime(2)


def _unnormalized(stage):
    a = stage.GetPrimAtPath("/my_asset/Cloud").GetAttribute("primvars:skel:jointWeights")
    w = np.array(a.Get())
    w[:4] *= 1.5
    a.Set(Vt.FloatArray.FromNumpy(w))


BAD_EDITS = {
    "element sizes": (_set_elsize, "elementSize"),
    "feature element size": (_feature_elsize, "features"),
    "nan": (_nan_point, "not finite"),
    "no skeleton": (_no_skeleton, "skeleton"),
    "cycle": (_cycle, "parent"),
    "repeated joint": (_repeat_joint, "repeat"),
    "fewer anim joints": (_fewer_anim_joints, "animates"),
    "missing scales": (_missing_scales, "scales"),
    "missing frame": (_missing_frame, "every frame"),
    "unnormalized": (_unnormalized, "sum to 1"),
}


@pytest.mark.parametrize("case", sorted(BAD_EDITS))
def test_bad_files_raise_format_error_and_fail_validation(tmp_path, good_usda, case):
    edit, words = BAD_EDITS[case]
    bad = edited_copy(good_usda, tmp_path / "bad.usda", edit)
    with pytest.raises(FormatError) as ei:
        usd.load(bad)
    assert str(bad) in str(ei.value) and words.lower() in str(ei.value).lower(), str(ei.value)
    rep = usd.validate(bad)  # reported, never raised
    assert not rep.ok and all(x.where for x in rep.problems)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_truncated_and_random_files(tmp_path, assets, suffix):
    good = usd.save(assets[4], tmp_path / f"g{suffix}")
    data = good.read_bytes()
    rng = np.random.default_rng(0)
    cases = {
        "half": data[: len(data) // 2],
        "tail": data[: len(data) - 100],
        "head": data[:64],
        "random": rng.integers(0, 256, size=5000, dtype=np.uint8).tobytes(),
        "empty": b"",
    }
    for nm, blob in cases.items():
        p = tmp_path / f"{nm}{suffix}"
        p.write_bytes(blob)
        with pytest.raises(FormatError) as ei:
            usd.load(p)
        assert str(p) in str(ei.value), (nm, str(ei.value))
        rep = usd.validate(p)
        assert not rep.ok, nm


def test_no_skinned_geometry_and_no_skelroot(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "x.usda"))
    UsdGeom.Xform.Define(stage, "/World")
    UsdGeom.Points.Define(stage, "/World/P").CreatePointsAttr([(0, 0, 0)])
    stage.GetRootLayer().Save()
    with pytest.raises(FormatError, match="no skeleton"):
        usd.load(tmp_path / "x.usda")
    stage = Usd.Stage.CreateNew(str(tmp_path / "y.usda"))
    UsdSkel.Root.Define(stage, "/R")
    UsdSkel.Skeleton.Define(stage, "/R/S").CreateJointsAttr(["a"])
    UsdGeom.Points.Define(stage, "/R/P").CreatePointsAttr([(0, 0, 0)])
    stage.GetRootLayer().Save()
    with pytest.raises(FormatError, match="bound to a skeleton"):
        usd.load(tmp_path / "y.usda")


def test_bad_assets_are_refused_before_writing(tmp_path, assets):
    a = rich_asset(k=4, n=60)
    a.points.positions[3, 0] = np.nan  # mutated after construction
    with pytest.raises(AssetError, match="points.positions"):
        usd.save(a, tmp_path / "x.usdc")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(InputError, match="unknown USD writer option"):
        usd.save(assets[4], tmp_path / "x.usdc", mesh_prox=True)
    with pytest.raises(FormatError, match="suffix"):
        usd.save(assets[4], tmp_path / "x.abc")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- atomic writes
@pytest.mark.parametrize("suffix", SUFFIXES)
def test_failing_save_leaves_old_file_intact_and_no_temp_files(
    tmp_path, assets, monkeypatch, suffix
):
    target = tmp_path / f"a{suffix}"
    usd.save(assets[4], target)
    before = target.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full (injected)")

    monkeypatch.setattr(usd.write, "_write_camera", boom)  # fail half-way through authoring
    with pytest.raises(RuntimeError, match="injected"):
        usd.save(assets[8], target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == [target.name]
    assert assets[4].differences(usd.load(target)) == []
    # a successful overwrite replaces the content, and a reload sees it (no stale USD layer cache)
    usd.save(assets[8], target)
    assert sorted(os.listdir(tmp_path)) == [target.name]
    assert assets[8].differences(usd.load(target)) == []


def test_usd_diagnostics_go_into_results_not_stderr(tmp_path, hassets, good_usda, capfd):
    p = usd.save(hassets[4], tmp_path / "a.usdc", mesh_proxy=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        usd.load(p)
        usd.validate(p)
    bad = edited_copy(good_usda, tmp_path / "bad.usda", _set_elsize)  # UsdSkel warns about this one
    with pytest.raises(FormatError):
        usd.load(bad)
    rep = usd.validate(bad)
    assert any("element size" in x.message for x in rep.problems if x.source == "USD")
    err = capfd.readouterr().err
    assert "Warning" not in err and "Error" not in err, err
