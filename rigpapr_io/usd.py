"""USD (UsdSkel) writer, reader and validator for ``RiggedPointAsset`` (docs/conventions.md).

Layout of a file written here (``<root>`` is the sanitised asset name, the default prim)::

    /<root>                 SkelRoot (identity)    rigpapr:formatVersion, assetName, provenance (JSON)
      Skel                  Skeleton (identity)    joints (path tokens), bindTransforms, restTransforms,
                                                   rigpapr:jointNames, exact rest TRS copies,
                                                   skel:animationSource -> the primary clip
      Animations/<clip>     SkelAnimation          translations, rotations, scales at 0..T-1,
                                                   rigpapr:clipName/clipIndex/fps/bindingFrame, exact scales
      Cloud                 Points (BindingAPI)    points, widths, ids, jointIndices/jointWeights (K),
                                                   primvars:rigpapr:features (D), primvars:rigpapr:influence,
                                                   displayColor, rigpapr:radius
      Proxy                 Mesh (BindingAPI)      optional octahedron per point, skinned the same way
      Cameras/<camera>      Camera                 xformOp:transform = cam_to_world^T, lens attributes,
                                                   exact rigpapr:fx/fy/cx/cy/width/height/near/far/name
      Renderer              Scope                  rigpapr:renderer:* (settings JSON, one array per weight)

Every ``rigpapr:`` attribute is listed in ``schemas/usd_namespace.md``. USD stores row-vector
matrices, so matrices are transposed here and nowhere else; USD's ``GfQuatf`` memory order is
(x, y, z, w), so quaternion arrays are reordered here and nowhere else.

Public API: ``save``, ``load``, ``read`` (asset + warnings), ``validate``, ``UsdWriteSettings``,
``UsdReadResult``, ``usdskel_skinned_points`` (UsdSkel's own skinning of a file, for checks).
"""
from __future__ import annotations

import contextlib
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .asset import RiggedPointAsset
from .atomic import atomic_path, partial_dir
from .errors import AssetError, FormatError

NS = "rigpapr"
FORMAT_VERSION = 1
USD_SUFFIXES = (".usdc", ".usda", ".usdz", ".usd")

# prim names below the root
SKEL, CLOUD, PROXY, ANIMS, CAMERAS, RENDERER = "Skel", "Cloud", "Proxy", "Animations", "Cameras", "Renderer"

# attribute names (documented in schemas/usd_namespace.md)
A_FORMAT_VERSION = f"{NS}:formatVersion"
A_WRITER = f"{NS}:writer"
A_ASSET_NAME = f"{NS}:assetName"
A_PROVENANCE = f"{NS}:provenance"
A_ROLE = f"{NS}:role"
A_JOINT_NAMES = f"{NS}:jointNames"
A_REST_T = f"{NS}:restTranslations"
A_REST_R = f"{NS}:restRotations"
A_REST_S = f"{NS}:restScales"
A_CLIP_NAME = f"{NS}:clipName"
A_CLIP_INDEX = f"{NS}:clipIndex"
A_FPS = f"{NS}:fps"
A_BINDING_FRAME = f"{NS}:bindingFrame"
A_NUM_FRAMES = f"{NS}:numFrames"
A_SCALES = f"{NS}:scales"
A_RADIUS = f"{NS}:radius"
A_FEATURE_DIM = f"{NS}:featureDim"
PV_FEATURES = f"{NS}:features"  # primvar base name -> attribute primvars:rigpapr:features
PV_INFLUENCE = f"{NS}:influence"
PV_POINT_INDEX = f"{NS}:pointIndex"
A_CAM = {k: f"{NS}:{k}" for k in ("name", "index", "fx", "fy", "cx", "cy", "width", "height", "near", "far")}
A_R_SETTINGS = f"{NS}:renderer:settings"
A_R_NAMES = f"{NS}:renderer:weightNames"
A_R_DTYPES = f"{NS}:renderer:weightDtypes"
A_R_WEIGHT = f"{NS}:renderer:w{{:04d}}"  # .format(i); its shape under  + ":shape"

ROLE_POINTS, ROLE_PROXY = "points", "meshProxy"
HALF_MAX = 65504.0
# camera lens convention: the horizontal aperture is fixed, the focal length follows fx
HORIZONTAL_APERTURE = 36.0


def _pxr():
    """Import usd-core lazily (its import is slow and it is an optional dependency of the runtime)."""
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt  # noqa: F401
    except ImportError as exc:  # pragma: no cover - environment dependent
        raise ImportError(f"{exc}; the USD format needs usd-core (pip install usd-core)") from exc
    import pxr

    return pxr


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class UsdWriteSettings:
    """Options of the USD writer. ``save(asset, path, preset=..., **fields)`` overrides fields."""

    mesh_proxy: bool = False
    """Also write a skinned ``UsdGeom.Mesh`` proxy (an octahedron per point, 6 vertices / 8 triangles,
    scaled by the point radius) bound to the same skeleton, so DCCs (Blender) show it moving. The
    reader ignores it."""
    proxy_influences: int | None = None
    """Influences per proxy vertex: None keeps all K (the proxy centroids then equal the skinned
    points); 4 keeps the top 4 renormalized (for importers limited to 4)."""
    proxy_scale: float = 1.0
    """Proxy octahedron size as a multiple of the point radius."""
    exact_copies: bool = True
    """Store float32-exact copies of data a native USD type would round (half scales, rest TRS as
    matrices, float lens attributes), so ``load`` is bit-exact. Off gives a pure-UsdSkel file whose
    reload loses those bits."""


PRESETS: dict[str, UsdWriteSettings] = {
    "default": UsdWriteSettings(),
    "dcc": UsdWriteSettings(mesh_proxy=True, proxy_influences=None),
    "engine": UsdWriteSettings(mesh_proxy=True, proxy_influences=4),
}


def _settings(preset: str | UsdWriteSettings | None, options: dict) -> UsdWriteSettings:
    if isinstance(preset, UsdWriteSettings):
        base = preset
    else:
        name = preset or "default"
        if name not in PRESETS:
            raise AssetError("usd.preset", f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
        base = PRESETS[name]
    known = set(UsdWriteSettings.__dataclass_fields__)
    bad = sorted(set(options) - known)
    if bad:
        raise AssetError("usd.options", f"unknown option(s) {bad}; expected some of {sorted(known)}")
    s = replace(base, **options)
    if s.proxy_influences is not None and int(s.proxy_influences) < 1:
        raise AssetError("usd.proxy_influences", f"must be None or >= 1, got {s.proxy_influences}")
    if not (math.isfinite(s.proxy_scale) and s.proxy_scale > 0):
        raise AssetError("usd.proxy_scale", f"must be > 0, got {s.proxy_scale}")
    return s


# ----------------------------------------------------------------------------- helpers
def sanitize_identifier(name: str) -> str:
    """A valid USD prim name (identifier) for ``name``: invalid characters become '_', a leading
    digit gets a '_' prefix, the empty name becomes '_'."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", str(name))
    if not s or s[0].isdigit():
        s = "_" + s
    return s


def unique_identifiers(names) -> list[str]:
    """Sanitised identifiers for ``names``, made unique by a numeric suffix where they collide."""
    out, used = [], set()
    for n in names:
        base = sanitize_identifier(n)
        s, i = base, 1
        while s in used:
            s, i = f"{base}_{i}", i + 1
        used.add(s)
        out.append(s)
    return out


def joint_paths(names, parents) -> list[str]:
    """UsdSkel joint path tokens (``root``, ``root/spine``, ...) from names and parents (parents first)."""
    ids = unique_identifiers(names)
    paths: list[str] = []
    for j, p in enumerate(parents):
        paths.append(ids[j] if p < 0 else f"{paths[int(p)]}/{ids[j]}")
    return paths


def wxyz_to_quatf_layout(q: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz -> GfQuatf memory order (x, y, z, w), float32 contiguous."""
    return np.ascontiguousarray(np.asarray(q, dtype=np.float32)[..., [1, 2, 3, 0]])


def quatf_layout_to_wxyz(q: np.ndarray) -> np.ndarray:
    """[..., 4] GfQuatf memory order (x, y, z, w) -> wxyz, float32 contiguous."""
    return np.ascontiguousarray(np.asarray(q, dtype=np.float32)[..., [3, 0, 1, 2]])


def row_matrices(m: np.ndarray) -> np.ndarray:
    """Column-vector [..., 4, 4] -> USD row-vector matrices (the transpose), float64 contiguous."""
    return np.ascontiguousarray(np.swapaxes(np.asarray(m, dtype=np.float64), -1, -2))


def compose_trs_np(t, q, s) -> np.ndarray:
    """Local T·R·S [..., 4, 4] float64 (column vectors) from t [..., 3], q [..., 4] wxyz, s [..., 3]."""
    import torch

    from .kinematics import compose_trs

    f64 = torch.float64
    return compose_trs(torch.as_tensor(np.asarray(t), dtype=f64), torch.as_tensor(np.asarray(q), dtype=f64),
                       torch.as_tensor(np.asarray(s), dtype=f64)).numpy()


def decompose_trs_np(m: np.ndarray, where: str = "matrix"):
    """Column-vector [B, 4, 4] -> (t [B,3], q [B,4] wxyz, s [B,3]) float64 with local = T·R·S.

    Raises ValueError naming ``where`` for sheared or singular matrices (not a TRS)."""
    import torch

    from .kinematics import matrix_to_quat

    m = np.asarray(m, dtype=np.float64)
    t = m[:, :3, 3].copy()
    rs = m[:, :3, :3]
    s = np.linalg.norm(rs, axis=1)  # R·diag(s) scales the columns of R
    if np.any(s < 1e-12):
        raise ValueError(f"{where}: singular transform (zero scale) at joint {int(np.argwhere(s < 1e-12)[0][0])}")
    neg = np.linalg.det(rs) < 0
    s[neg, 0] *= -1
    r = rs / s[:, None, :]
    err = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2)) if len(r) else np.zeros(0)
    if np.any(err > 1e-4):
        raise ValueError(f"{where}: joint {int(np.argmax(err))} is sheared (not a translate-rotate-scale)")
    q = matrix_to_quat(torch.as_tensor(r)).numpy()
    return t, q, s


def _json_dumps(obj, field_name: str) -> str:
    try:
        return json.dumps(obj, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise AssetError(field_name, f"must be JSON-serialisable: {exc}") from None


@contextlib.contextmanager
def tf_errors_as_format_errors(path, action: str):
    """Turn USD's own error reporting (``pxr.Tf.ErrorException``) into a FormatError naming ``path``."""
    from pxr import Tf

    try:
        yield
    except Tf.ErrorException as exc:
        msgs = [" ".join(str(a.commentary).split()) for a in exc.args if getattr(a, "commentary", None)]
        msgs = [re.sub(r"pxrInternal_v\d+_\d+_\d+__pxrReserved__::", "", m) for m in msgs] or [" ".join(str(exc).split())]
        detail = msgs[0] if len(msgs) == 1 else f"{msgs[0]} ({msgs[-1]})"
        raise FormatError(path, f"USD could not {action}: {detail[:600]}") from None


def open_stage(path, warnings_out: list | None = None):
    """``Usd.Stage.Open`` that sees the file as it is on disk now: USD keeps layers in a registry by
    path, so a layer loaded before the file was replaced would be reused stale; a clean one is
    reloaded (an in-memory layer with unsaved edits is left alone, with a warning). Tf errors become
    FormatError naming ``path``."""
    from pxr import Sdf, Usd

    with tf_errors_as_format_errors(path, "open the file"):
        existing = Sdf.Layer.Find(str(path))
        if existing:
            if existing.dirty:
                if warnings_out is not None:
                    warnings_out.append("the file is open in this process with unsaved edits; reading those edits")
            else:
                existing.Reload(True)
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    if stage is None:
        raise FormatError(path, "USD could not open the file")
    return stage


def check_asset(asset) -> None:
    """Re-check every invariant of ``asset`` (cheap; catches arrays mutated after construction)."""
    if not isinstance(asset, RiggedPointAsset):
        raise AssetError("asset", f"expected a RiggedPointAsset, got {type(asset).__name__}")
    parts = [asset.points, asset.skeleton, *asset.animations, *asset.cameras]
    if asset.renderer is not None:
        parts.append(asset.renderer)
    for part in parts:
        part.__post_init__()
    _check_skin_fast(asset.skin)
    asset.__post_init__()
    for a in asset.animations:
        big = np.abs(a.scales) > HALF_MAX
        if big.any():
            raise AssetError(f"animation[{a.name}].scales", f"|scale| > {HALF_MAX} cannot be stored in UsdSkel's half3 scales")


def _check_skin_fast(skin) -> None:
    """``Skin``'s invariants, re-checked without temporaries (Skin.__post_init__ costs ~0.3 s at 1M x 8)."""
    from .asset import WEIGHT_SUM_TOL

    idx, w = skin.joint_indices, skin.joint_weights
    if not (isinstance(idx, np.ndarray) and isinstance(w, np.ndarray) and idx.dtype == np.int32
            and w.dtype == np.float32 and idx.ndim == 2 and idx.shape == w.shape and w.shape[1] >= 1):
        skin.__post_init__()  # coerces or raises the precise AssetError
        idx, w = skin.joint_indices, skin.joint_weights
    if not np.isfinite(w).all() or w.min() < 0:
        raise AssetError("skin.joint_weights", "weights must be finite and non-negative")
    s = w.sum(axis=1, dtype=np.float64)
    if np.abs(s - 1).max() > WEIGHT_SUM_TOL:
        i = int(np.argmax(np.abs(s - 1)))
        raise AssetError("skin.joint_weights", f"weights must sum to 1 per point; point {i} sums to {s[i]:.6g}")
    if w.shape[1] > 1 and np.any(w[:, 1:] > w[:, :-1]):
        raise AssetError("skin.joint_weights", "weights must be sorted by decreasing weight")
    if idx.min() < 0:
        raise AssetError("skin.joint_indices", "joint indices must be >= 0")


# ----------------------------------------------------------------------------- writer
def save(asset: RiggedPointAsset, path, *, preset: str | UsdWriteSettings | None = None, **options) -> Path:
    """Write ``asset`` to ``path`` (``.usdc``, ``.usda``, ``.usd`` = crate, or ``.usdz``), atomically.

    options: fields of ``UsdWriteSettings`` (e.g. ``mesh_proxy=True``); ``preset`` picks a named base
    ("default", "dcc", "engine"). Bad input raises AssetError before anything is written."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in USD_SUFFIXES:
        raise FormatError(path, f"not a USD suffix '{path.suffix}'; expected one of {list(USD_SUFFIXES)}")
    settings = _settings(preset, options)
    check_asset(asset)
    prov_json = _json_dumps(asset.provenance.to_dict(), "provenance")
    settings_json = _json_dumps(asset.renderer.settings, "renderer.settings") if asset.renderer is not None else None
    _pxr()
    try:
        with tf_errors_as_format_errors(path, "write the file"):
            if suffix == ".usdz":
                with atomic_path(path) as tmp, partial_dir(path) as d:
                    inner = Path(d) / (sanitize_identifier(path.stem) + ".usdc")
                    _write_stage(asset, inner, settings, prov_json, settings_json)
                    _package_usdz(inner, tmp)
            else:
                with atomic_path(path) as tmp:
                    _write_stage(asset, tmp, settings, prov_json, settings_json)
    except OSError as exc:
        raise FormatError(path, f"cannot write the file: {exc.strerror or exc}") from None
    return path


def _package_usdz(usdc: Path, out: Path) -> None:
    from pxr import Sdf

    writer = Sdf.ZipFileWriter.CreateNew(str(out))
    try:
        writer.AddFile(str(usdc), usdc.name)
    except BaseException:
        writer.Discard()
        raise
    if not writer.Save():
        raise FormatError(out, "could not write the usdz package")


def _write_stage(asset: RiggedPointAsset, path: Path, st: UsdWriteSettings, prov_json: str,
                 settings_json: str | None) -> None:
    from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

    from . import __version__

    stage = Usd.Stage.CreateNew(str(path))
    if stage is None:
        raise FormatError(path, "USD could not create the file")
    skel_ = asset.skeleton
    b = skel_.num_joints
    anims = asset.animations
    primary = anims[0] if anims else None

    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if asset.up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, asset.meters_per_unit)
    stage.SetTimeCodesPerSecond(primary.fps if primary else 30.0)
    stage.SetFramesPerSecond(primary.fps if primary else 30.0)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(primary.num_frames - 1, 0) if primary else 0)

    root_path = Sdf.Path("/" + sanitize_identifier(asset.name))
    root = UsdSkel.Root.Define(stage, root_path)
    stage.SetDefaultPrim(root.GetPrim())
    rp = root.GetPrim()
    rp.CreateAttribute(A_FORMAT_VERSION, Sdf.ValueTypeNames.Int, custom=True).Set(FORMAT_VERSION)
    rp.CreateAttribute(A_WRITER, Sdf.ValueTypeNames.String, custom=True).Set(f"rigpapr {__version__}")
    rp.CreateAttribute(A_ASSET_NAME, Sdf.ValueTypeNames.String, custom=True).Set(asset.name)
    rp.CreateAttribute(A_PROVENANCE, Sdf.ValueTypeNames.String, custom=True).Set(prov_json)

    # -- skeleton
    jpaths = joint_paths(skel_.names, skel_.parents)
    tokens = Vt.TokenArray(jpaths)
    skel = UsdSkel.Skeleton.Define(stage, root_path.AppendChild(SKEL))
    sp = skel.GetPrim()
    skel.CreateJointsAttr(tokens)
    skel.CreateJointNamesAttr(Vt.TokenArray(skel_.names))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(row_matrices(skel_.bind_matrices)))
    rest_local = compose_trs_np(skel_.rest_translations, skel_.rest_rotations, skel_.rest_scales)
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(row_matrices(rest_local)))
    sp.CreateAttribute(A_JOINT_NAMES, Sdf.ValueTypeNames.StringArray, custom=True).Set(Vt.StringArray(skel_.names))
    if st.exact_copies:
        sp.CreateAttribute(A_REST_T, Sdf.ValueTypeNames.Float3Array, custom=True).Set(
            Vt.Vec3fArray.FromNumpy(skel_.rest_translations))
        sp.CreateAttribute(A_REST_R, Sdf.ValueTypeNames.QuatfArray, custom=True).Set(
            Vt.QuatfArray.FromNumpy(wxyz_to_quatf_layout(skel_.rest_rotations)))
        sp.CreateAttribute(A_REST_S, Sdf.ValueTypeNames.Float3Array, custom=True).Set(
            Vt.Vec3fArray.FromNumpy(skel_.rest_scales))

    # -- animations
    if anims:
        UsdGeom.Scope.Define(stage, root_path.AppendChild(ANIMS))
    clip_ids = unique_identifiers(a.name for a in anims)
    anim_paths = []
    for ci, (a, cid) in enumerate(zip(anims, clip_ids)):
        ap = root_path.AppendChild(ANIMS).AppendChild(cid)
        anim_paths.append(ap)
        an = UsdSkel.Animation.Define(stage, ap)
        p = an.GetPrim()
        an.CreateJointsAttr(tokens)
        p.CreateAttribute(A_CLIP_NAME, Sdf.ValueTypeNames.String, custom=True).Set(a.name)
        p.CreateAttribute(A_CLIP_INDEX, Sdf.ValueTypeNames.Int, custom=True).Set(ci)
        p.CreateAttribute(A_FPS, Sdf.ValueTypeNames.Double, custom=True).Set(a.fps)
        p.CreateAttribute(A_NUM_FRAMES, Sdf.ValueTypeNames.Int, custom=True).Set(a.num_frames)
        p.CreateAttribute(A_BINDING_FRAME, Sdf.ValueTypeNames.Int, custom=True).Set(
            -1 if a.binding_frame is None else a.binding_frame)
        tr, rot, sc = an.CreateTranslationsAttr(), an.CreateRotationsAttr(), an.CreateScalesAttr()
        exact = p.CreateAttribute(A_SCALES, Sdf.ValueTypeNames.Float3Array, custom=True) if st.exact_copies else None
        q_layout = wxyz_to_quatf_layout(a.rotations)
        s_half = a.scales.astype(np.float16)
        with Sdf.ChangeBlock():
            for f in range(a.num_frames):
                tc = Usd.TimeCode(f)
                tr.Set(Vt.Vec3fArray.FromNumpy(a.translations[f]), tc)
                rot.Set(Vt.QuatfArray.FromNumpy(q_layout[f]), tc)
                sc.Set(Vt.Vec3hArray.FromNumpy(s_half[f]), tc)
                if exact is not None:
                    exact.Set(Vt.Vec3fArray.FromNumpy(a.scales[f]), tc)
    if anims:
        UsdSkel.BindingAPI.Apply(sp).CreateAnimationSourceRel().SetTargets([anim_paths[0]])

    # -- points
    pc, skin = asset.points, asset.skin
    n, k = pc.num_points, skin.k
    pts = UsdGeom.Points.Define(stage, root_path.AppendChild(CLOUD))
    pp = pts.GetPrim()
    pp.CreateAttribute(A_ROLE, Sdf.ValueTypeNames.Token, custom=True).Set(ROLE_POINTS)
    pts.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pc.positions))
    pts.CreateWidthsAttr(Vt.FloatArray([2.0 * pc.radius]))
    pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    pts.CreateIdsAttr(Vt.Int64Array.FromNumpy(np.arange(n, dtype=np.int64)))
    lo, hi = pc.positions.min(0).astype(np.float64) - pc.radius, pc.positions.max(0).astype(np.float64) + pc.radius
    pts.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32)))
    pp.CreateAttribute(A_RADIUS, Sdf.ValueTypeNames.Double, custom=True).Set(pc.radius)
    _bind(pp, skel, skin.joint_indices, skin.joint_weights)
    pv = UsdGeom.PrimvarsAPI(pp)
    d = pc.feature_dim
    if d > 0:
        pv.CreatePrimvar(PV_FEATURES, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex, d).Set(
            Vt.FloatArray.FromNumpy(pc.features.reshape(-1)))
    pp.CreateAttribute(A_FEATURE_DIM, Sdf.ValueTypeNames.Int, custom=True).Set(d)
    pv.CreatePrimvar(PV_INFLUENCE, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set(
        Vt.FloatArray.FromNumpy(pc.influence))
    if pc.colors is not None:
        pts.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(Vt.Vec3fArray.FromNumpy(pc.colors))

    # -- optional mesh proxy
    if st.mesh_proxy:
        _write_proxy(stage, root_path.AppendChild(PROXY), skel, asset, st)

    # -- cameras
    if asset.cameras:
        UsdGeom.Scope.Define(stage, root_path.AppendChild(CAMERAS))
    for ci, (c, cid) in enumerate(zip(asset.cameras, unique_identifiers(c.name for c in asset.cameras))):
        _write_camera(stage, root_path.AppendChild(CAMERAS).AppendChild(cid), c, ci, st)

    # -- renderer
    if asset.renderer is not None:
        _write_renderer(stage, root_path.AppendChild(RENDERER), asset.renderer, settings_json)

    stage.GetRootLayer().Save()
    del stage


def _bind(prim, skel, idx: np.ndarray, w: np.ndarray) -> None:
    from pxr import Gf, UsdSkel, Vt

    k = idx.shape[1]
    b = UsdSkel.BindingAPI.Apply(prim)
    b.CreateSkeletonRel().SetTargets([skel.GetPath()])
    b.CreateJointIndicesPrimvar(constant=False, elementSize=k).Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(idx, np.int32).reshape(-1)))
    b.CreateJointWeightsPrimvar(constant=False, elementSize=k).Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(w, np.float32).reshape(-1)))
    b.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))


# octahedron: vertices +x -x +y -y +z -z; 8 outward (counter-clockwise) triangles
_OCTA_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64)
_OCTA_TRIS = np.array([[0, 2, 4], [0, 5, 2], [0, 4, 3], [0, 3, 5], [1, 4, 2], [1, 2, 5], [1, 3, 4], [1, 5, 3]], np.int32)


def octahedron_proxy(positions: np.ndarray, radius: float):
    """Proxy geometry: (vertices [6N, 3] float32, face vertex indices [8N*3] int32).

    Vertex 6i+v belongs to point i; the 6 vertices of a point are symmetric about it."""
    p = np.asarray(positions, dtype=np.float64)
    verts = (p[:, None, :] + radius * _OCTA_DIRS[None]).astype(np.float32).reshape(-1, 3)
    faces = (_OCTA_TRIS[None] + 6 * np.arange(len(p), dtype=np.int32)[:, None, None]).reshape(-1)
    return verts, faces


def _write_proxy(stage, path, skel, asset: RiggedPointAsset, st: UsdWriteSettings) -> None:
    from pxr import Sdf, UsdGeom, Vt

    from .asset import Skin

    pc, skin = asset.points, asset.skin
    n = pc.num_points
    verts, faces = octahedron_proxy(pc.positions, pc.radius * st.proxy_scale)
    mesh = UsdGeom.Mesh.Define(stage, path)
    mp = mesh.GetPrim()
    mp.CreateAttribute(A_ROLE, Sdf.ValueTypeNames.Token, custom=True).Set(ROLE_PROXY)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(verts))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(8 * n, 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([verts.min(0), verts.max(0)])))
    idx, w = skin.joint_indices, skin.joint_weights
    if st.proxy_influences is not None and st.proxy_influences < skin.k:
        s = Skin.from_topk(idx[:, :st.proxy_influences], w[:, :st.proxy_influences])
        idx, w = s.joint_indices, s.joint_weights
    _bind(mp, skel, np.repeat(idx, 6, axis=0), np.repeat(w, 6, axis=0))
    col = pc.colors if pc.colors is not None else np.full((n, 3), 0.6, np.float32)
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(Vt.Vec3fArray.FromNumpy(np.repeat(col, 6, axis=0)))
    UsdGeom.PrimvarsAPI(mp).CreatePrimvar(PV_POINT_INDEX, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex).Set(
        Vt.IntArray.FromNumpy(np.repeat(np.arange(n, dtype=np.int32), 6)))


def camera_lens(c) -> dict:
    """USD lens attributes (focalLength, apertures and their offsets, in one unit) for a pinhole camera."""
    hap = HORIZONTAL_APERTURE
    focal = c.fx * hap / c.width
    vap = focal * c.height / c.fy
    return {"focalLength": focal, "horizontalAperture": hap, "verticalAperture": vap,
            "horizontalApertureOffset": (0.5 * c.width - c.cx) * hap / c.width,
            "verticalApertureOffset": (c.cy - 0.5 * c.height) * vap / c.height}


def intrinsics_from_lens(lens: dict, width: int, height: int) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) from USD lens attributes and an image size (inverse of ``camera_lens``)."""
    f, hap, vap = lens["focalLength"], lens["horizontalAperture"], lens["verticalAperture"]
    fx, fy = f * width / hap, f * height / vap
    cx = 0.5 * width - lens["horizontalApertureOffset"] * width / hap
    cy = 0.5 * height + lens["verticalApertureOffset"] * height / vap
    return fx, fy, cx, cy


def _write_camera(stage, path, c, index: int, st: UsdWriteSettings) -> None:
    from pxr import Gf, Sdf, UsdGeom

    cam = UsdGeom.Camera.Define(stage, path)
    cam.AddTransformOp().Set(Gf.Matrix4d(row_matrices(c.cam_to_world).tolist()))
    cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    lens = camera_lens(c)
    cam.CreateFocalLengthAttr(lens["focalLength"])
    cam.CreateHorizontalApertureAttr(lens["horizontalAperture"])
    cam.CreateVerticalApertureAttr(lens["verticalAperture"])
    cam.CreateHorizontalApertureOffsetAttr(lens["horizontalApertureOffset"])
    cam.CreateVerticalApertureOffsetAttr(lens["verticalApertureOffset"])
    cam.CreateClippingRangeAttr(Gf.Vec2f(c.near, c.far))
    p = cam.GetPrim()
    p.CreateAttribute(A_CAM["name"], Sdf.ValueTypeNames.String, custom=True).Set(c.name)
    p.CreateAttribute(A_CAM["index"], Sdf.ValueTypeNames.Int, custom=True).Set(index)
    p.CreateAttribute(A_CAM["width"], Sdf.ValueTypeNames.Int, custom=True).Set(c.width)
    p.CreateAttribute(A_CAM["height"], Sdf.ValueTypeNames.Int, custom=True).Set(c.height)
    if st.exact_copies:
        for k in ("fx", "fy", "cx", "cy", "near", "far"):
            p.CreateAttribute(A_CAM[k], Sdf.ValueTypeNames.Double, custom=True).Set(float(getattr(c, k)))


# numpy dtype -> (Sdf type name attribute, Vt array class name); the reader casts back to the dtype
_WEIGHT_TYPES = {
    "float32": ("FloatArray", "FloatArray"), "int8": ("IntArray", "IntArray"), "int16": ("IntArray", "IntArray"),
    "int32": ("IntArray", "IntArray"), "int64": ("Int64Array", "Int64Array"), "uint8": ("UCharArray", "UCharArray"),
    "uint16": ("UIntArray", "UIntArray"), "uint32": ("UIntArray", "UIntArray"), "uint64": ("UInt64Array", "UInt64Array"),
}
_WEIGHT_STORE = {"int8": np.int32, "int16": np.int32, "uint16": np.uint32}


def _write_renderer(stage, path, r, settings_json: str) -> None:
    from pxr import Sdf, UsdGeom, Vt

    scope = UsdGeom.Scope.Define(stage, path)
    p = scope.GetPrim()
    p.CreateAttribute(A_R_SETTINGS, Sdf.ValueTypeNames.String, custom=True).Set(settings_json)
    names = list(r.weights)
    dtypes = [r.weights[k].dtype.name for k in names]
    for k, dt in zip(names, dtypes):
        if dt not in _WEIGHT_TYPES:
            raise AssetError(f"renderer.weights[{k}]", f"dtype {dt} has no USD array type; expected one of {sorted(_WEIGHT_TYPES)}")
    p.CreateAttribute(A_R_NAMES, Sdf.ValueTypeNames.StringArray, custom=True).Set(Vt.StringArray(names))
    p.CreateAttribute(A_R_DTYPES, Sdf.ValueTypeNames.StringArray, custom=True).Set(Vt.StringArray(dtypes))
    for i, (k, dt) in enumerate(zip(names, dtypes)):
        a = r.weights[k]
        tname, vname = _WEIGHT_TYPES[dt]
        flat = np.ascontiguousarray(a.reshape(-1).astype(_WEIGHT_STORE.get(dt, a.dtype), copy=False))
        attr = A_R_WEIGHT.format(i)
        p.CreateAttribute(attr, getattr(Sdf.ValueTypeNames, tname), custom=True).Set(getattr(Vt, vname).FromNumpy(flat))
        p.CreateAttribute(attr + ":shape", Sdf.ValueTypeNames.Int64Array, custom=True).Set(
            Vt.Int64Array.FromNumpy(np.asarray(a.shape, dtype=np.int64)))


# ----------------------------------------------------------------------------- reader / validator
@dataclass
class UsdReadResult:
    """What ``read`` found: the asset plus where it came from in the file."""

    asset: RiggedPointAsset
    warnings: list = field(default_factory=list)
    """Human-readable notes: native data that disagreed with the exact copies, foreign-file fallbacks."""
    foreign: bool = False
    """True when the file was not written by RigPAPR (no rigpapr:formatVersion)."""
    skeleton_prim: str = ""
    points_prim: str = ""
    proxy_prim: str | None = None
    clip_prims: list = field(default_factory=list)
    """Prim path of each clip's SkelAnimation, in ``asset.animations`` order."""
    clip_time_codes: list = field(default_factory=list)
    """For each clip, the USD time code of each frame ([T] float64)."""


def read(path) -> UsdReadResult:
    """Read a USD file into a RiggedPointAsset with the reader's warnings (see ``load``)."""
    from .usd_reader import read_usd

    return read_usd(path)


def load(path) -> RiggedPointAsset:
    """Read a RiggedPointAsset from a USD file; warnings of the reader are issued with ``warnings.warn``.

    Our own files round-trip bit-exactly; foreign UsdSkel files load their skinned Points or Mesh
    prim (features empty, influence zeros, no renderer). Bad files raise FormatError naming the file."""
    import warnings

    res = read(path)
    for w in res.warnings:
        warnings.warn(f"{path}: {w}", stacklevel=2)
    return res.asset


def validate(path, **options):
    """UsdValidation plus the project's checks and UsdSkel-vs-``asset.pose`` skinning; see ``usd_check``."""
    from .usd_check import validate_usd

    return validate_usd(path, **options)


def usdskel_skinned_points(path, clip: int = 0, frames=None, prim: str | None = None):
    """UsdSkel's own skinning (SkelQuery.ComputeSkinningTransforms + SkinningQuery.ComputeSkinnedPoints,
    then the Skeleton's local-to-world) of ``prim`` (default: the cloud) of ``path`` for ``clip``.

    Returns [F, V, 3] float64 world positions for the given frame indices (default: all)."""
    from .usd_check import usdskel_skin_file

    return usdskel_skin_file(path, clip, frames, prim)
