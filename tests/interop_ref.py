"""Independent references for the interop tests (tests/io/test_view.py, tests/io/test_interop_*.py) and
tools/interop_measure.py.

Nothing here goes through the engine under test: the proxy is read from the written .glb with a
minimal GLB parser of its own (not rigpapr_io's reader), skinned in float64 with the asset's joint
world matrices, and rasterized by a brute-force numpy z-buffer at pixel centres with the camera
formula of docs/conventions.md.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NODE_DIR = ROOT / "tools" / "node"
"""The Node scripts and their packages (``npm ci --prefix tools/node``)."""
NODE_MODULES = NODE_DIR / "node_modules"
BLENDER_SCRIPT = ROOT / "tests" / "interop" / "blender_skin.py"
_DTYPES = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
EXTRAS_KEY = "RIGPAPR_point_cloud"


# ----------------------------------------------------------------------------- GLB
def read_glb(path) -> tuple[dict, bytearray]:
    raw = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<III", raw, 0)
    assert magic == 0x46546C67 and version == 2, f"{path}: not a GLB 2.0"
    jlen, jtype = struct.unpack_from("<II", raw, 12)
    doc = json.loads(raw[20 : 20 + jlen])
    off = 20 + jlen
    blen, _ = struct.unpack_from("<II", raw, off)
    return doc, bytearray(raw[off + 8 : off + 8 + blen])


def write_glb(path, doc: dict, binary: bytes) -> None:
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary = bytes(binary) + b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    Path(path).write_bytes(
        struct.pack("<III", 0x46546C67, 2, total)
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(binary), 0x004E4942)
        + binary
    )


def _accessor_span(doc: dict, index: int):
    a = doc["accessors"][index]
    v = doc["bufferViews"][a["bufferView"]]
    dt = np.dtype(_DTYPES[a["componentType"]])
    width = _WIDTH[a["type"]]
    stride = v.get("byteStride") or dt.itemsize * width
    start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    return start, stride, dt, width, a["count"]


def accessor(doc: dict, binary, index: int) -> np.ndarray:
    start, stride, dt, width, count = _accessor_span(doc, index)
    out = np.empty((count, width), dt)
    for i in range(count):
        out[i] = np.frombuffer(binary, dt, width, start + i * stride)
    return out


def write_accessor(doc: dict, binary: bytearray, index: int, values: np.ndarray) -> None:
    start, stride, dt, width, count = _accessor_span(doc, index)
    values = np.asarray(values, dt).reshape(count, width)
    for i in range(count):
        binary[start + i * stride : start + i * stride + dt.itemsize * width] = values[i].tobytes()


@dataclass
class Proxy:
    """The skinned triangle proxy as written: vertices [V,3] (bind space), faces [F,3], joints [V,4],
    weights [V,4] (float64), colors [V,3], point index [V]."""

    positions: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    colors: np.ndarray
    point_index: np.ndarray


def _proxy_primitive(doc: dict) -> dict:
    ext = doc["extras"][EXTRAS_KEY]
    return doc["meshes"][ext["proxy"]["mesh"]]["primitives"][0]


def read_proxy(path) -> Proxy:
    doc, binary = read_glb(path)
    prim = _proxy_primitive(doc)
    at = prim["attributes"]
    pos = accessor(doc, binary, at["POSITION"]).astype(np.float64)
    faces = accessor(doc, binary, prim["indices"]).reshape(-1, 3).astype(np.int64)
    link = accessor(doc, binary, at["_POINT_INDEX"]).astype(np.float64)
    return Proxy(
        pos,
        faces,
        accessor(doc, binary, at["JOINTS_0"]).astype(np.int64),
        accessor(doc, binary, at["WEIGHTS_0"]).astype(np.float64),
        accessor(doc, binary, at["COLOR_0"]).astype(np.float64),
        (link[:, 0] + 16777216 * link[:, 1]).astype(np.int64),
    )


def corrupt_proxy_joints(src, dst, shift: int = 1) -> None:
    """A deliberately broken export: the proxy's JOINTS_0 rotated by ``shift`` joints (j -> (j+shift) mod B),
    so every octahedron follows the wrong bones. Everything else is byte-identical."""
    doc, binary = read_glb(src)
    prim = _proxy_primitive(doc)
    nb = len(doc["skins"][0]["joints"])
    j = accessor(doc, binary, prim["attributes"]["JOINTS_0"]).astype(np.int64)
    write_accessor(doc, binary, prim["attributes"]["JOINTS_0"], (j + shift) % nb)
    write_glb(dst, doc, binary)


def corrupt_point_joints(src, dst, shift: int = 1) -> None:
    """Same for the POINTS primitive's JOINTS_0 (and JOINTS_1 when present)."""
    doc, binary = read_glb(src)
    ext = doc["extras"][EXTRAS_KEY]
    prim = doc["meshes"][ext["points"]["mesh"]]["primitives"][0]
    nb = len(doc["skins"][0]["joints"])
    for name in ext["points"]["joints"]:
        j = accessor(doc, binary, prim["attributes"][name]).astype(np.int64)
        write_accessor(doc, binary, prim["attributes"][name], (j + shift) % nb)
    write_glb(dst, doc, binary)


# ----------------------------------------------------------------------------- skinning
def skin(
    positions: np.ndarray, joints: np.ndarray, weights: np.ndarray, skin_mats: np.ndarray
) -> np.ndarray:
    """Plain float64 LBS: positions [V,3], joints/weights [V,K], skin_mats [B,4,4] -> [V,3]."""
    p = np.concatenate([positions, np.ones((len(positions), 1))], axis=1)
    out = np.zeros((len(positions), 3))
    for k in range(joints.shape[1]):
        m = skin_mats[joints[:, k]]  # [V,4,4]
        out += weights[:, k : k + 1] * np.einsum("vij,vj->vi", m, p)[:, :3]
    return out


def skin_mats(asset, frame: int, clip: int = 0) -> np.ndarray:
    return asset.joint_world(frame, clip) @ np.linalg.inv(asset.skeleton.bind_matrices)


def proxy_at(asset, proxy: Proxy, frame: int, clip: int = 0) -> np.ndarray:
    return skin(proxy.positions, proxy.joints, proxy.weights, skin_mats(asset, frame, clip))


def centroids(vertices: np.ndarray, per: int = 6) -> np.ndarray:
    return np.asarray(vertices, np.float64).reshape(-1, per, 3).mean(1)


# ----------------------------------------------------------------------------- raster
def rasterize(vertices, faces, colors, camera, background=(1.0, 1.0, 1.0)):
    """Brute-force z-buffer at pixel centres (u+0.5, v+0.5): (rgb [H,W,3] float64, mask [H,W] bool).

    vertices [V,3] world, faces [F,3], colors [V,3] (flat per face: the mean of its vertices)."""
    v = np.asarray(vertices, np.float64)
    w2c = np.linalg.inv(camera.cam_to_world)
    vc = v @ w2c[:3, :3].T + w2c[:3, 3]
    zf = -vc[:, 2]
    assert np.all(zf > camera.near), (
        "the reference rasterizer needs every vertex in front of the camera"
    )
    u = camera.cx + camera.fx * vc[:, 0] / zf
    vv = camera.cy - camera.fy * vc[:, 1] / zf
    h, w = camera.height, camera.width
    depth = np.full((h, w), np.inf)
    rgb = np.empty((h, w, 3))
    rgb[:] = background
    mask = np.zeros((h, w), bool)
    fcol = np.asarray(colors, np.float64)[faces].mean(1)
    for f, (a, b, c) in enumerate(faces):
        xs, ys = np.array([u[a], u[b], u[c]]), np.array([vv[a], vv[b], vv[c]])
        x0, x1 = max(int(np.floor(xs.min() - 0.5)), 0), min(int(np.ceil(xs.max() - 0.5)), w - 1)
        y0, y1 = max(int(np.floor(ys.min() - 0.5)), 0), min(int(np.ceil(ys.max() - 0.5)), h - 1)
        if x1 < x0 or y1 < y0:
            continue
        px, py = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        area = (xs[1] - xs[0]) * (ys[2] - ys[0]) - (xs[2] - xs[0]) * (ys[1] - ys[0])
        if abs(area) < 1e-12:
            continue
        l0 = ((xs[1] - px) * (ys[2] - py) - (xs[2] - px) * (ys[1] - py)) / area
        l1 = ((xs[2] - px) * (ys[0] - py) - (xs[0] - px) * (ys[2] - py)) / area
        l2 = 1 - l0 - l1
        inside = (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        if not inside.any():
            continue
        # perspective-correct view depth: 1/z interpolates linearly in screen space
        inv_z = l0 / zf[a] + l1 / zf[b] + l2 / zf[c]
        z = 1.0 / inv_z
        sub = depth[y0 : y1 + 1, x0 : x1 + 1]
        win = inside & (z < sub)
        sub[win] = z[win]
        rgb[y0 : y1 + 1, x0 : x1 + 1][win] = fcol[f]
        mask[y0 : y1 + 1, x0 : x1 + 1][win] = True
    return rgb, mask


def image_mask(rgb: np.ndarray, background=(1.0, 1.0, 1.0), tol: float = 0.08) -> np.ndarray:
    return np.abs(np.asarray(rgb, np.float64)[..., :3] - np.asarray(background)).max(-1) > tol


def iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / u) if u else 1.0


def load_png(path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), np.float64) / 255.0


@dataclass
class Comparison:
    iou: float
    color_mae: float  # mean |rgb difference| over pixels both masks cover
    ref_pixels: int
    shot_pixels: int

    def ok(self, min_iou: float = 0.95, max_color: float = 0.03) -> bool:
        return self.iou >= min_iou and self.color_mae <= max_color


def compare(shot_rgb: np.ndarray, ref_rgb: np.ndarray, ref_mask: np.ndarray) -> Comparison:
    m = image_mask(shot_rgb)
    both = m & ref_mask
    mae = float(np.abs(shot_rgb[..., :3] - ref_rgb)[both].mean()) if both.any() else 1.0
    return Comparison(iou(m, ref_mask), mae, int(ref_mask.sum()), int(m.sum()))


def save_side_by_side(path, shot_rgb, ref_rgb) -> None:
    from PIL import Image

    a = np.concatenate(
        [shot_rgb[..., :3], np.ones((shot_rgb.shape[0], 4, 3)) * 0.5, ref_rgb], axis=1
    )
    Image.fromarray((np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path)


# ----------------------------------------------------------------------------- tools
def node_available(*packages: str) -> str | None:
    """None when node and the npm packages are installed in tools/node, else why not."""
    if shutil.which("node") is None:
        return "Node.js ('node') is not on PATH"
    missing = [p for p in packages if not (NODE_MODULES / p).is_dir()]
    if missing:
        return f"npm packages {missing} missing in {NODE_DIR}: run `npm ci --prefix tools/node`"
    return None


def chromium_path() -> str | None:
    for c in (os.environ.get("RIGPAPR_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if c and shutil.which(c):
            return shutil.which(c)
    return None


def run_node(script: str, *args, timeout: float = 300.0) -> dict:
    proc = subprocess.run(
        ["node", str(NODE_DIR / script), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=NODE_DIR,
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"node {script} failed (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}"
        )
    return json.loads(proc.stdout)
