"""The vocabulary of RigPAPR's USD files: prim names, ``rigpapr:`` attribute names, constants and the
layout the writer, the reader and the checks agree on (docs/conventions.md).

Layout of a file written here (``<root>`` is the sanitised asset name, the default prim)::

    /<root>                 SkelRoot (identity)    rigpapr:formatVersion, assetName, provenance (JSON),
                                                   kind component, extentsHint per frame
      Skel                  Skeleton (identity)    joints (path tokens), bindTransforms, restTransforms,
                                                   rigpapr:jointNames, exact rest TRS copies,
                                                   skel:animationSource -> the primary clip
      Animations/<clip>     SkelAnimation          translations, rotations, scales at 0..T-1,
                                                   rigpapr:clipName/clipIndex/fps/bindingFrame, exact scales
      Cloud                 Points (BindingAPI)    points, widths, ids, jointIndices/jointWeights (K),
                                                   primvars:rigpapr:features (D), primvars:rigpapr:influence,
                                                   displayColor, rigpapr:radius
      Proxy                 Mesh (BindingAPI)      optional octahedron per point, skinned the same way,
                                                   purpose proxy (the Points then purpose render)
      Renderer              Scope                  rigpapr:renderer:* (settings JSON, one array per weight)
    /Cameras/<camera>       Camera                 beside the model: xformOp:transform = cam_to_world^T,
                                                   lens attributes, clippingRange around the subject,
                                                   exact rigpapr:fx/fy/cx/cy/width/height/near/far/name

Every ``rigpapr:`` attribute is listed in ``schemas/usd_namespace.md``. USD stores row-vector
matrices, so matrices are transposed here and nowhere else; USD's ``GfQuatf`` memory order is
(x, y, z, w), so quaternion arrays are reordered here and nowhere else.
"""

from __future__ import annotations

import re

import numpy as np

NS = "rigpapr"
FORMAT_VERSION = 1
USD_SUFFIXES = (".usdc", ".usda", ".usdz", ".usd")

# prim names below the root
SKEL, CLOUD, PROXY, ANIMS, CAMERAS, RENDERER = (
    "Skel",
    "Cloud",
    "Proxy",
    "Animations",
    "Cameras",
    "Renderer",
)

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
A_CAM = {
    k: f"{NS}:{k}"
    for k in ("name", "index", "fx", "fy", "cx", "cy", "width", "height", "near", "far")
}
A_R_SETTINGS = f"{NS}:renderer:settings"
A_R_NAMES = f"{NS}:renderer:weightNames"
A_R_DTYPES = f"{NS}:renderer:weightDtypes"
A_R_WEIGHT = f"{NS}:renderer:w{{:04d}}"  # .format(i); its shape under  + ":shape"

ROLE_POINTS, ROLE_PROXY = "points", "meshProxy"
HALF_MAX = 65504.0
# camera lens convention: the horizontal aperture is fixed, the focal length follows fx
HORIZONTAL_APERTURE = 36.0

# numpy dtype -> (Sdf type name attribute, Vt array class name); the reader casts back to the dtype
WEIGHT_TYPES = {
    "float32": ("FloatArray", "FloatArray"),
    "int8": ("IntArray", "IntArray"),
    "int16": ("IntArray", "IntArray"),
    "int32": ("IntArray", "IntArray"),
    "int64": ("Int64Array", "Int64Array"),
    "uint8": ("UCharArray", "UCharArray"),
    "uint16": ("UIntArray", "UIntArray"),
    "uint32": ("UIntArray", "UIntArray"),
    "uint64": ("UInt64Array", "UInt64Array"),
}
WEIGHT_STORE = {"int8": np.int32, "int16": np.int32, "uint16": np.uint32}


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


def camera_lens(c) -> dict:
    """USD lens attributes (focalLength, apertures and their offsets, in one unit) for a pinhole camera."""
    hap = HORIZONTAL_APERTURE
    focal = c.fx * hap / c.width
    vap = focal * c.height / c.fy
    return {
        "focalLength": focal,
        "horizontalAperture": hap,
        "verticalAperture": vap,
        "horizontalApertureOffset": (0.5 * c.width - c.cx) * hap / c.width,
        "verticalApertureOffset": (c.cy - 0.5 * c.height) * vap / c.height,
    }


def intrinsics_from_lens(lens: dict, width: int, height: int) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) from USD lens attributes and an image size (inverse of ``camera_lens``)."""
    f, hap, vap = lens["focalLength"], lens["horizontalAperture"], lens["verticalAperture"]
    fx, fy = f * width / hap, f * height / vap
    cx = 0.5 * width - lens["horizontalApertureOffset"] * width / hap
    cy = 0.5 * height + lens["verticalApertureOffset"] * height / vap
    return fx, fy, cx, cy
