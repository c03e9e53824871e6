"""The vocabulary of RigPAPR's glTF files: names, constants and the layout the writer, the reader and
the checks agree on.

Layout of a written file (described for readers in ``extras.RIGPAPR_point_cloud``, whose JSON
Schema is ``schemas/gltf_extension.schema.json``):

- node j = joint j (rest TRS, rotation xyzw), one skin over them, inverse bind matrices
  ``inv(bind)`` as float32 with an exact last row; the float64 bind matrices also as raw bytes of
  buffer 0 (the reader prefers them when they agree with ``inv(IBM)`` to float32 precision);
- a POINTS (mode 0) primitive with POSITION (bind space), JOINTS_n / WEIGHTS_n (K padded to a
  multiple of 4 with joint 0 / weight 0), ``_FEATURE_k`` VEC4 float (D padded to a multiple of 4),
  ``_INFLUENCE`` VEC4 = (tau, 0, 0, 0), COLOR_0 when the cloud has colours;
- a skinned triangle proxy (mode 4, on by default): one octahedron per point (6 vertices, half-size
  ``proxy_scale * points.radius``), top-4 influences renormalized, ``_POINT_INDEX`` VEC4 float =
  (i mod 2^24, i div 2^24, 0, 0), COLOR_0, an unlit material. For clouds over
  ``proxy_max_points`` the proxy covers a deterministic random subset (the link says which);
- one animation per clip (primary first): rotation channels for every joint, translation channels
  for the root and any joint whose track differs from its rest, scale channels only where scales
  differ from rest; LINEAR, key times frame / fps;
- the cameras as glTF perspective cameras (yfov, aspectRatio) on nodes with the camera pose
  (glTF cameras look down -Z like ours); the exact intrinsics in the extras;
- renderer weights as raw little-endian byte ranges of buffer 0 with (name, dtype, shape,
  byteOffset, byteLength) descriptors; settings and provenance as JSON.

Why extras and raw byte ranges rather than an ``extensions`` entry and bufferViews: the Khronos
validator reports an unknown extension (UNSUPPORTED_EXTENSION) and every bufferView no accessor
uses (UNUSED_OBJECT) as infos; extras and unreferenced buffer bytes give 0 errors, 0 warnings,
0 infos.
"""

from __future__ import annotations

import numpy as np

from ..asset import normalize_float32

# -- RigPAPR's own names
EXTRAS_KEY = "RIGPAPR_point_cloud"
"""Key of the document's ``extras`` object that describes a RigPAPR file."""
SCHEMA_ID = "rigpapr.gltf/1"
SCHEMA_FILE = "gltf_extension.schema.json"
"""JSON Schema of ``extras[EXTRAS_KEY]`` (in ``rigpapr_io/schemas``)."""
POINT_INDEX_ATTR = "_POINT_INDEX"
INFLUENCE_ATTR = "_INFLUENCE"
POINT_INDEX_BASE = 1 << 24  # floats hold integers exactly below 2**24: index = x + 2**24 * y

# -- glTF 2.0 constants
GLB_MAGIC = 0x46546C67  # b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
BYTE, UBYTE, SHORT, USHORT, UINT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
COMPONENT_DTYPES = {
    BYTE: np.int8,
    UBYTE: np.uint8,
    SHORT: np.int16,
    USHORT: np.uint16,
    UINT: np.uint32,
    FLOAT: np.float32,
}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
MAX_VERTEX_STRIDE = 252  # glTF byteStride limit for vertex attributes
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
CLAMP_TO_EDGE, MIRRORED_REPEAT, REPEAT = 33071, 33648, 10497  # sampler wrap modes

# -- the proxy's geometry: rigpapr_io.proxy (shared with the USD writer)


def proxy_subset(num_points: int, max_points: int | None) -> np.ndarray:
    """Indices of the points that get a proxy octahedron: all, or a deterministic sorted random subset."""
    if max_points is None or num_points <= max_points:
        return np.arange(num_points, dtype=np.int64)
    rng = np.random.default_rng(0)
    return np.sort(rng.choice(num_points, size=int(max_points), replace=False))


def proxy_weights(asset, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Top-4 influences of points ``idx`` of a RiggedPointAsset, renormalized (what every engine
    skins): (joints [M, 4] int64, weights [M, 4] float32)."""
    k = min(4, asset.skin.k)
    j = asset.skin.joint_indices[idx, :k].astype(np.int64)
    w = asset.skin.joint_weights[idx, :k].astype(np.float64)
    w32 = normalize_float32(w)
    j = np.where(w32 > 0, j, 0)
    if k < 4:
        j = np.pad(j, ((0, 0), (0, 4 - k)))
        w32 = np.pad(w32, ((0, 0), (0, 4 - k)))
    return j, w32
