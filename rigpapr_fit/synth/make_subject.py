"""Procedural subjects with exact ground truth: a joint tree fleshed out by tapered capsules,
meshed, skinned, textured and animated into a glTF 2.0 binary (.glb).

    python -m rigpapr_fit.synth.make_subject walker --out assets/Walker.glb
    python -m rigpapr_fit.synth.make_subject --all --out-dir assets

Each subject (``SUBJECTS``) is a ``SubjectSpec``: joints (name, parent, rest position; a leaf
joint marks a limb's tip, as artists' rigs do), tapered capsules along bones, a colour palette
and a looping clip of per-joint local rotations (and a root translation). The surface is the
zero level set of the capsules' union (marching cubes on a grid whose voxel is a fraction of the
thinnest radius); a vertex's skin weights come from its distance to the capsules (a Gaussian of
the distance beyond the nearest one, in units of that capsule's radius; top 4, renormalised), a
capsule's weight belonging to the joint at its head (the joint the bone rotates about). UVs are
a box projection (each triangle onto the plane facing its normal, into its own tile of the
texture), and the texture is multi-octave value noise with spots and stripes in the palette, so
that every region of the surface has detail. Everything is deterministic for the spec's seed:
the same spec writes the same bytes.

The file is the ground truth: ``rigpapr synth`` poses it with its own skinning. Units are metres,
+Y up, the subject facing +Z.
"""

from __future__ import annotations

import argparse
import io
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rigpapr_io.errors import InputError

__all__ = [
    "SubjectSpec",
    "SubjectMesh",
    "SUBJECTS",
    "build_subject",
    "mesh_subject",
    "write_glb",
    "make_subject",
    "pose_world",
]


@dataclass
class SubjectSpec:
    """A procedural subject.

    joints: names; parents [J] (-1 for the root, parents before children); rest [J, 3] world
    positions (m); capsules: (joint_a, joint_b, radius_a, radius_b) tapered capsules along the
    segment between two joints, skinned to ``joint_a`` (the bone's head: list the parent first);
    clip: a function (t seconds, rest) -> (local rotations [J, 3] axis-angle in the parent's frame,
    root translation offset [3]); duration: seconds of the loop; fps: keys per second; voxel:
    marching-cubes voxel as a fraction of the thinnest capsule radius; palette: RGB colours in 0..1
    of the texture; seed: of the texture's noise."""

    name: str
    joints: list
    parents: list
    rest: np.ndarray
    capsules: list
    clip: object
    duration: float = 1.0
    fps: int = 24
    voxel: float = 0.6
    palette: tuple = ((0.55, 0.35, 0.2), (0.85, 0.7, 0.45), (0.2, 0.12, 0.08))
    seed: int = 0
    clip_name: str = "Walk"
    limbs: int = 0
    """leaf joints of the rig (limb tips: legs, arms, head, tail ...)"""


@dataclass
class SubjectMesh:
    """One skinned mesh part: vertices [V, 3] (bind pose = rest), faces [F, 3], uv [V, 2] (glTF,
    origin top-left), joints [V, 4] and weights [V, 4] (indices into the subject's joints), and its
    material: texture [H, W, 3] uint8 or None, base_color RGBA."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    texture: np.ndarray | None = None
    base_color: tuple = (1.0, 1.0, 1.0, 1.0)
    name: str = "body"


# ----------------------------------------------------------------------------- geometry
def _capsule_distance(x: np.ndarray, a, b, ra, rb):
    """Signed distance [N] of points [N, 3] to a tapered capsule (radius ra at a, rb at b; the
    radius interpolated linearly along the axis, a sphere at each end; a good approximation for
    gentle tapers) and the axis parameter t [N] in [0, 1]."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ab = b - a
    t = np.clip(((x - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    d = np.linalg.norm(x - (a + t[:, None] * ab), axis=1)
    return d - (ra + t * (rb - ra)), t


def _capsule_distances(spec: SubjectSpec, rest: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.empty((len(x), len(spec.capsules)))
    for k, (ja, jb, ra, rb) in enumerate(spec.capsules):
        out[:, k] = _capsule_distance(x, rest[ja], rest[jb], ra, rb)[0]
    return out


def mesh_subject(
    spec: SubjectSpec, capsules: list | None = None, texture: np.ndarray | None = None
) -> SubjectMesh:
    """Mesh, skin and UV-map the union of ``capsules`` (default: all of the spec's, as indices)."""
    from skimage.measure import marching_cubes

    rest = np.asarray(spec.rest, np.float64)
    caps = list(range(len(spec.capsules))) if capsules is None else list(capsules)
    rmin = min(min(spec.capsules[k][2], spec.capsules[k][3]) for k in caps)
    h = spec.voxel * rmin
    lo = np.min(
        [
            np.minimum(rest[spec.capsules[k][0]], rest[spec.capsules[k][1]])
            - max(spec.capsules[k][2:])
            for k in caps
        ],
        0,
    )
    hi = np.max(
        [
            np.maximum(rest[spec.capsules[k][0]], rest[spec.capsules[k][1]])
            + max(spec.capsules[k][2:])
            for k in caps
        ],
        0,
    )
    lo, hi = lo - 2 * h, hi + 2 * h
    shape = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[i] + h * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sd = np.full(len(grid), np.inf)
    for k in caps:
        ja, jb, ra, rb = spec.capsules[k]
        sd = np.minimum(sd, _capsule_distance(grid, rest[ja], rest[jb], ra, rb)[0])
    verts, faces, _, _ = marching_cubes(sd.reshape(shape), 0.0, spacing=(h, h, h))
    verts = verts + lo
    faces = faces.astype(
        np.int64
    )  # outward (counter-clockwise seen from outside) for a negative-inside field
    # box-projected UVs: split vertices by the projection plane of the triangles using them
    n = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    plane = np.argmax(np.abs(n), axis=1)  # 0: the YZ plane (faces +-X), 1: XZ, 2: XY
    key = faces * 3 + plane[:, None]
    uniq, inv = np.unique(key.ravel(), return_inverse=True)
    v_idx, v_plane = uniq // 3, uniq % 3
    new_faces = inv.reshape(-1, 3).astype(np.int64)
    pv = verts[v_idx]
    span = float((hi - lo).max())
    dims = {0: (2, 1), 1: (0, 2), 2: (0, 1)}
    uv = np.empty((len(pv), 2))
    tile = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])
    for p, (i, j) in dims.items():
        sel = v_plane == p
        uv[sel, 0] = tile[p, 0] + 0.5 * (0.02 + 0.96 * (pv[sel, i] - lo[i]) / span)
        uv[sel, 1] = tile[p, 1] + 0.5 * (0.02 + 0.96 * (hi[j] - pv[sel, j]) / span)
    joints, weights = _skin(spec, rest, pv, caps)
    return SubjectMesh(pv, new_faces, uv, joints, weights, texture)


def _skin(spec: SubjectSpec, rest: np.ndarray, x: np.ndarray, caps: list, falloff: float = 0.6):
    """Top-4 joint weights of points [N, 3]: w_k = exp(-((d_k - d_min) / (falloff r_k))^2) over the
    capsules k (d: distance beyond the capsule's surface, r its mean radius), summed into each
    capsule's head joint."""
    d = _capsule_distances(spec, rest, x)[:, caps]
    r = np.array([0.5 * (spec.capsules[k][2] + spec.capsules[k][3]) for k in caps])
    w = np.exp(-(((d - d.min(1, keepdims=True)) / (falloff * r[None])) ** 2))
    dense = np.zeros((len(x), len(spec.joints)))
    for c, k in enumerate(caps):
        dense[:, spec.capsules[k][0]] += w[:, c]
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    top = np.take_along_axis(dense, order, 1)
    top[top < 0.02 * top[:, :1]] = 0.0
    top = top / top.sum(1, keepdims=True)
    joints = np.where(top > 0, order, 0)
    return joints.astype(np.int64), top


# ----------------------------------------------------------------------------- texture
def make_texture(palette, seed: int, size: int = 256) -> np.ndarray:
    """[size, size, 3] uint8: multi-octave value noise mapped through the palette, with spots and
    stripes (detail at every scale from 1/4 of the texture to a few texels)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / size
    field_ = np.zeros((size, size))
    amp = 1.0
    for cells in (4, 8, 16, 32, 64):
        g = rng.random((cells + 1, cells + 1))
        fx, fy = xx * cells, yy * cells
        x0, y0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
        sx, sy = fx - x0, fy - y0
        sx, sy = sx * sx * (3 - 2 * sx), sy * sy * (3 - 2 * sy)
        v = (1 - sy) * ((1 - sx) * g[y0, x0] + sx * g[y0, x0 + 1]) + sy * (
            (1 - sx) * g[y0 + 1, x0] + sx * g[y0 + 1, x0 + 1]
        )
        field_ += amp * v
        amp *= 0.55
    field_ = (field_ - field_.min()) / max(np.ptp(field_), 1e-12)
    pal = np.asarray(palette, np.float64)
    a, b = pal[0], pal[1]
    img = a[None, None] * (1 - field_[..., None]) + b[None, None] * field_[..., None]
    stripes = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * 9 + 3 * field_))
    img = img * (0.8 + 0.2 * stripes[..., None])
    for _ in range(60):  # spots in the third colour
        cx, cy, rad = rng.random(), rng.random(), 0.01 + 0.03 * rng.random()
        m = (xx - cx) ** 2 + (yy - cy) ** 2 < rad**2
        img[m] = 0.3 * img[m] + 0.7 * pal[2]
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- posing
def _rotvec_to_quat(rv: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz unit quaternions of axis-angle vectors [..., 3]."""
    th = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * th
    s = np.where(th > 1e-12, np.sin(half) / np.maximum(th, 1e-300), 0.5)
    return np.concatenate([np.cos(half), rv * s], -1)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def local_pose(spec: SubjectSpec, t: float):
    """(local translations [J, 3], local rotations [J, 4] wxyz) of the clip at time t (seconds):
    the rest offsets from the parent (the root's rest position plus the clip's offset) and the
    clip's rotations. These are the values written as keys."""
    rest = np.asarray(spec.rest, np.float64)
    rv, root_off = spec.clip(float(t), rest)
    tr = np.empty_like(rest)
    for j, p in enumerate(spec.parents):
        tr[j] = rest[j] - (rest[p] if p >= 0 else 0.0)
    tr[0] = tr[0] + np.asarray(root_off, np.float64)
    return tr, _rotvec_to_quat(np.asarray(rv, np.float64))


def pose_world(spec: SubjectSpec, tr: np.ndarray, q: np.ndarray) -> np.ndarray:
    """[J, 4, 4] world matrices from local translations and wxyz rotations (parents first)."""
    out = np.empty((len(spec.joints), 4, 4))
    for j, p in enumerate(spec.parents):
        m = np.eye(4)
        m[:3, :3] = _quat_matrix(q[j] / np.linalg.norm(q[j]))
        m[:3, 3] = tr[j]
        out[j] = m if p < 0 else out[p] @ m
    return out


# ----------------------------------------------------------------------------- glTF binary
class _Buffer:
    def __init__(self):
        self.blob = bytearray()
        self.views, self.accessors = [], []

    def view(self, raw: bytes, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob += b"\0"
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(raw)}
        if target is not None:
            v["target"] = target
        self.views.append(v)
        self.blob += raw
        return len(self.views) - 1

    def accessor(
        self,
        data: np.ndarray,
        ctype: int,
        typ: str,
        target: int | None = None,
        minmax: bool = False,
        normalized: bool = False,
    ) -> int:
        dt = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}[ctype]
        arr = np.ascontiguousarray(np.asarray(data).astype(dt))
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[typ]
        acc = {
            "bufferView": self.view(arr.tobytes(), target),
            "componentType": ctype,
            "count": int(arr.size // n),
            "type": typ,
        }
        if normalized:
            acc["normalized"] = True
        if minmax:
            a2 = arr.reshape(-1, n)
            acc["min"] = [float(x) for x in a2.min(0)]
            acc["max"] = [float(x) for x in a2.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _png(img: np.ndarray) -> bytes:
    from PIL import Image

    bio = io.BytesIO()
    Image.fromarray(img).save(bio, format="PNG", optimize=True)
    return bio.getvalue()


def write_glb(path, spec: SubjectSpec, meshes: list, separate_skins: bool = False) -> Path:
    """Write ``meshes`` (SubjectMesh parts) skinned to the spec's joint tree, with its clip sampled
    at ``spec.fps`` (LINEAR; the last key equals the first for a loop), as a .glb at ``path``.
    ``separate_skins``: give each mesh node its own skin listing only the joints it uses (in
    reverse order), as exporters of multi-mesh characters do; else one skin for all."""
    path = Path(path)
    rest = np.asarray(spec.rest, np.float64)
    jn = len(spec.joints)
    buf = _Buffer()
    # joints are nodes 0..J-1
    nodes = []
    tr0, q0 = local_pose(spec, 0.0)
    for j, name in enumerate(spec.joints):
        nd = {"name": name, "translation": [float(x) for x in tr0[j]]}
        kids = [c for c, p in enumerate(spec.parents) if p == j]
        if kids:
            nd["children"] = kids
        nodes.append(nd)
    ibm_all = np.stack(
        [np.linalg.inv(_translation(rest[j])) for j in range(jn)]
    )  # bind = rest, no rotation
    skins, materials, textures, images, gmeshes = [], [], [], [], []
    mesh_nodes = []
    for mi, m in enumerate(meshes):
        if separate_skins:
            used = np.unique(m.joints[m.weights > 0])
            order = used[::-1]
            local = {int(j): k for k, j in enumerate(order)}
            jj = np.where(m.weights > 0, np.vectorize(lambda x: local.get(int(x), 0))(m.joints), 0)
            skin_joints = [int(j) for j in order]
        else:
            jj, skin_joints = m.joints, list(range(jn))
        if separate_skins or not skins:
            ibm = ibm_all[skin_joints].transpose(0, 2, 1).reshape(len(skin_joints), 16)
            skins.append(
                {
                    "joints": skin_joints,
                    "inverseBindMatrices": buf.accessor(ibm, 5126, "MAT4"),
                    "skeleton": 0,
                    "name": f"skin_{m.name}" if separate_skins else "skin",
                }
            )
        mat = {
            "name": m.name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [float(c) for c in m.base_color],
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0,
            },
        }
        if m.texture is not None:
            images.append({"bufferView": buf.view(_png(m.texture)), "mimeType": "image/png"})
            textures.append({"source": len(images) - 1, "sampler": 0})
            mat["pbrMetallicRoughness"]["baseColorTexture"] = {"index": len(textures) - 1}
        materials.append(mat)
        big = len(m.vertices) > 65535
        attrs = {
            "POSITION": buf.accessor(m.vertices, 5126, "VEC3", 34962, minmax=True),
            "TEXCOORD_0": buf.accessor(m.uv, 5126, "VEC2", 34962),
            "JOINTS_0": buf.accessor(jj, 5121 if max(skin_joints) < 256 else 5123, "VEC4", 34962),
            "WEIGHTS_0": buf.accessor(m.weights, 5126, "VEC4", 34962),
        }
        idx = buf.accessor(m.faces.ravel(), 5125 if big else 5123, "SCALAR", 34963)
        gmeshes.append(
            {"name": m.name, "primitives": [{"attributes": attrs, "indices": idx, "material": mi}]}
        )
        nodes.append({"name": m.name, "mesh": mi, "skin": len(skins) - 1})
        mesh_nodes.append(len(nodes) - 1)
    # the clip
    n_keys = int(round(spec.duration * spec.fps)) + 1
    times = np.linspace(0.0, spec.duration, n_keys)
    poses = [local_pose(spec, t) for t in times]
    t_acc = buf.accessor(times, 5126, "SCALAR", minmax=True)
    samplers, channels = [], []
    for j in range(jn):
        q = np.stack([p[1][j] for p in poses])  # wxyz
        for k in range(1, len(q)):  # shortest path between keys
            if float(q[k] @ q[k - 1]) < 0:
                q[k] = -q[k]
        samplers.append(
            {
                "input": t_acc,
                "output": buf.accessor(q[:, [1, 2, 3, 0]], 5126, "VEC4"),
                "interpolation": "LINEAR",
            }
        )
        channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "rotation"}})
    root_t = np.stack([p[0][0] for p in poses])
    samplers.append(
        {"input": t_acc, "output": buf.accessor(root_t, 5126, "VEC3"), "interpolation": "LINEAR"}
    )
    channels.append({"sampler": len(samplers) - 1, "target": {"node": 0, "path": "translation"}})
    doc = {
        "asset": {
            "version": "2.0",
            "generator": "rigpapr_fit.synth.make_subject",
            "copyright": "CC0 1.0 (procedural subject made by RigPAPR)",
        },
        "scene": 0,
        "scenes": [{"nodes": [0] + mesh_nodes}],
        "nodes": nodes,
        "meshes": gmeshes,
        "skins": skins,
        "materials": materials,
        "animations": [{"name": spec.clip_name, "samplers": samplers, "channels": channels}],
        "accessors": buf.accessors,
        "bufferViews": buf.views,
        "buffers": [{"byteLength": len(buf.blob)}],
    }
    if textures:
        doc.update(
            textures=textures,
            images=images,
            samplers=[{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}],
        )
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * ((-len(js)) % 4)
    bin_ = bytes(buf.blob) + b"\0" * ((-len(buf.blob)) % 4)
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(bin_))
    out += (
        struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(bin_), 0x004E4942)
        + bin_
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(out)
    tmp.replace(path)
    return path


def _translation(p) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = p
    return m


# ----------------------------------------------------------------------------- the subjects
def _walker() -> SubjectSpec:
    """A humanoid walker, 1.8 m: pelvis, spine, chest, neck, head; arms with elbows and hands;
    legs with knees, ankles and toes (5 limb tips: head, two hands, two toes)."""
    names, parents, rest = [], [], []

    def add(name, parent, p):
        names.append(name)
        parents.append(names.index(parent) if parent else -1)
        rest.append(p)

    add("pelvis", None, [0, 0.95, 0])
    add("spine", "pelvis", [0, 1.12, 0])
    add("chest", "spine", [0, 1.32, 0])
    add("neck", "chest", [0, 1.50, 0])
    add("head", "neck", [0, 1.60, 0.01])
    add("head_end", "head", [0, 1.80, 0.02])
    for s, side in ((1, "l"), (-1, "r")):
        add(f"shoulder_{side}", "chest", [s * 0.19, 1.43, 0])
        add(f"elbow_{side}", f"shoulder_{side}", [s * 0.36, 1.20, -0.02])
        add(f"wrist_{side}", f"elbow_{side}", [s * 0.50, 0.97, 0.02])
        add(f"hand_{side}", f"wrist_{side}", [s * 0.56, 0.86, 0.04])
    for s, side in ((1, "l"), (-1, "r")):
        add(f"hip_{side}", "pelvis", [s * 0.11, 0.90, 0])
        add(f"knee_{side}", f"hip_{side}", [s * 0.13, 0.50, 0.02])
        add(f"ankle_{side}", f"knee_{side}", [s * 0.15, 0.09, -0.01])
        add(f"toe_{side}", f"ankle_{side}", [s * 0.16, 0.04, 0.15])
    j = {n: i for i, n in enumerate(names)}
    caps = [
        (j["pelvis"], j["spine"], 0.15, 0.14),
        (j["spine"], j["chest"], 0.14, 0.16),
        (j["chest"], j["neck"], 0.13, 0.06),
        (j["neck"], j["head"], 0.055, 0.06),
        (j["head"], j["head_end"], 0.10, 0.09),
    ]
    for side in "lr":
        caps += [
            (j[f"shoulder_{side}"], j[f"elbow_{side}"], 0.05, 0.042),
            (j[f"elbow_{side}"], j[f"wrist_{side}"], 0.042, 0.035),
            (j[f"wrist_{side}"], j[f"hand_{side}"], 0.04, 0.035),
            (j[f"hip_{side}"], j[f"knee_{side}"], 0.075, 0.058),
            (j[f"knee_{side}"], j[f"ankle_{side}"], 0.058, 0.045),
            (j[f"ankle_{side}"], j[f"toe_{side}"], 0.045, 0.035),
        ]

    def clip(t, rest_):
        ph = 2 * np.pi * t  # one stride per second
        rv = np.zeros((len(names), 3))
        for s, side in ((1, "l"), (-1, "r")):
            sw = s * np.sin(ph)
            rv[j[f"hip_{side}"]] = [-0.45 * sw, 0, 0]
            rv[j[f"knee_{side}"]] = [0.55 * max(0.0, np.sin(ph + s * np.pi / 2 + np.pi / 2)), 0, 0]
            rv[j[f"ankle_{side}"]] = [-0.2 * sw, 0, 0]
            rv[j[f"shoulder_{side}"]] = [0.4 * sw, 0, -s * 0.15]
            rv[j[f"elbow_{side}"]] = [-0.35 - 0.2 * max(0.0, sw), 0, 0]
        rv[j["spine"]] = [0.04, 0.12 * np.sin(ph), 0]
        rv[j["neck"]] = [0.0, -0.1 * np.sin(ph), 0.05 * np.cos(2 * ph)]
        return rv, [0.0, 0.02 * np.cos(2 * ph), 0.0]

    return SubjectSpec(
        "Walker",
        names,
        parents,
        np.array(rest, float),
        caps,
        clip,
        duration=1.0,
        palette=((0.25, 0.35, 0.6), (0.9, 0.75, 0.55), (0.1, 0.1, 0.15)),
        seed=1,
        limbs=5,
    )


def _hexapod() -> SubjectSpec:
    """A six-legged crawler, 1.3 m long: head, thorax, abdomen along Z, six three-segment legs
    (coxa up and out, femur, tibia down to the ground), walking a tripod gait (8 limb tips: six
    feet, the head's and the abdomen's ends)."""
    names, parents, rest = [], [], []

    def add(name, parent, p):
        names.append(name)
        parents.append(names.index(parent) if parent else -1)
        rest.append(p)

    add("thorax", None, [0, 0.38, 0.0])
    add("neck", "thorax", [0, 0.40, 0.20])
    add("head", "neck", [0, 0.42, 0.30])
    add("head_end", "head", [0, 0.42, 0.45])
    add("waist", "thorax", [0, 0.39, -0.18])
    add("abdomen", "waist", [0, 0.42, -0.32])
    add("abdomen_end", "abdomen", [0, 0.45, -0.68])
    legs = []
    for i, z in enumerate((0.13, 0.0, -0.13)):
        for s, side in ((1, "l"), (-1, "r")):
            nm = f"leg{i}_{side}"
            spread = (0.35, 0.0, -0.35)[i]  # front legs reach forward, hind legs back
            d = np.array([s * np.cos(spread), 0, np.sin(spread)])
            hip = np.array([s * 0.09, 0.37, z])
            knee = hip + 0.30 * d + [0, 0.17, 0]
            foot = hip + 0.62 * d + [0, -0.37 + 0.0, 0]
            add(f"{nm}_hip", "thorax", hip)
            add(f"{nm}_knee", f"{nm}_hip", knee)
            add(f"{nm}_foot", f"{nm}_knee", foot)
            legs.append((nm, s, i))
    j = {n: k for k, n in enumerate(names)}
    caps = [
        (j["thorax"], j["neck"], 0.11, 0.08),
        (j["neck"], j["head"], 0.07, 0.075),
        (j["head"], j["head_end"], 0.085, 0.05),
        (j["thorax"], j["waist"], 0.11, 0.07),
        (j["waist"], j["abdomen"], 0.08, 0.15),
        (j["abdomen"], j["abdomen_end"], 0.15, 0.06),
    ]
    for nm, s, i in legs:
        caps += [
            (j[f"{nm}_hip"], j[f"{nm}_knee"], 0.032, 0.028),
            (j[f"{nm}_knee"], j[f"{nm}_foot"], 0.028, 0.02),
        ]

    def clip(t, rest_):
        ph = 2 * np.pi * t
        rv = np.zeros((len(names), 3))
        for nm, s, i in legs:
            group = (i + (s > 0)) % 2  # tripods: L0 R1 L2 / R0 L1 R2
            p = ph + group * np.pi
            rv[j[f"{nm}_hip"]] = [0, 0.35 * np.sin(p), s * 0.25 * max(0.0, np.cos(p))]
            rv[j[f"{nm}_knee"]] = [0, 0, -s * 0.15 * max(0.0, np.cos(p))]
        rv[j["neck"]] = [0.05 * np.sin(2 * ph), 0.12 * np.sin(ph), 0]
        rv[j["waist"]] = [0.06 * np.sin(2 * ph), -0.1 * np.sin(ph), 0]
        return rv, [0.0, 0.01 * np.cos(2 * ph), 0.0]

    return SubjectSpec(
        "Hexapod",
        names,
        parents,
        np.array(rest, float),
        caps,
        clip,
        duration=1.0,
        voxel=0.8,
        palette=((0.15, 0.3, 0.12), (0.65, 0.75, 0.2), (0.05, 0.05, 0.03)),
        seed=2,
        limbs=8,
    )


def _serpent() -> SubjectSpec:
    """A snake, 2.2 m: a chain of 12 spine joints along Z, thick behind the head and tapering to a
    thin tail, swimming with a travelling yaw wave and a raised head (2 limb tips: head and tail)."""
    n = 12
    names = ["head_end", "head"] + [f"spine{k}" for k in range(1, n)] + ["tail_end"]
    z = np.concatenate([[1.15, 1.0], np.linspace(0.85, -0.95, n - 1), [-1.05]])
    y = 0.09 + 0.12 * np.clip((z - 0.6) / 0.55, 0, 1)
    rest = np.stack([np.zeros_like(z), y, z], 1)
    # the root is mid-body (spine6): build the tree outwards from it
    root = 7
    order = [root] + list(range(root - 1, -1, -1)) + list(range(root + 1, len(names)))
    par = {root: -1}
    for k in range(root - 1, -1, -1):
        par[k] = k + 1
    for k in range(root + 1, len(names)):
        par[k] = k - 1
    idx = {old: new for new, old in enumerate(order)}
    names2 = [names[o] for o in order]
    parents2 = [idx[par[o]] if par[o] >= 0 else -1 for o in order]
    rest2 = rest[order]
    radius = lambda k: float(
        np.interp(
            z[k], [-1.05, -0.5, 0.5, 0.85, 1.0, 1.15], [0.015, 0.05, 0.085, 0.07, 0.075, 0.05]
        )
    )  # noqa: E731
    caps = []
    for o in order[1:]:
        a, b = idx[par[o]], idx[o]
        caps.append((a, b, radius(par[o]), radius(o)))

    def clip(t, rest_):
        ph = 2 * np.pi * t
        rv = np.zeros((len(names2), 3))
        for new, o in enumerate(order):
            if o == 0 or new == 0:
                continue
            s = (root - o) / n  # position along the body from the root (head +, tail -)
            rv[new] = [0, 0.32 * np.sin(ph - 2 * np.pi * 0.9 * s) * (1.0 if o > root else 0.6), 0]
        rv[idx[1]] += [-0.1 + 0.08 * np.sin(ph), 0, 0]  # the head nods
        return rv, [0.0, 0.0, 0.0]

    return SubjectSpec(
        "Serpent",
        names2,
        parents2,
        rest2,
        caps,
        clip,
        duration=1.0,
        voxel=0.8,
        palette=((0.55, 0.45, 0.2), (0.25, 0.2, 0.1), (0.9, 0.85, 0.6)),
        seed=3,
        limbs=2,
    )


SUBJECTS = {"walker": _walker, "hexapod": _hexapod, "serpent": _serpent}


def build_subject(name: str) -> SubjectSpec:
    """The spec of a named subject (``SUBJECTS``)."""
    key = name.lower()
    if key not in SUBJECTS:
        raise InputError(f"subject: unknown name '{name}' (expected one of {sorted(SUBJECTS)})")
    return SUBJECTS[key]()


def make_subject(name: str, out) -> Path:
    """Build, mesh, texture and write the named subject as one skinned mesh to ``out`` (.glb)."""
    spec = build_subject(name)
    m = mesh_subject(spec, texture=make_texture(spec.palette, spec.seed))
    return write_glb(out, spec, [m])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m rigpapr_fit.synth.make_subject", description=__doc__.splitlines()[0]
    )
    ap.add_argument("name", nargs="?", help=f"one of {sorted(SUBJECTS)}")
    ap.add_argument("--out", help="output .glb (default: <Name>.glb in --out-dir)")
    ap.add_argument(
        "--out-dir", default=".", help="folder for --all or a default --out (default: .)"
    )
    ap.add_argument("--all", action="store_true", help="write every subject")
    a = ap.parse_args(argv)
    names = sorted(SUBJECTS) if a.all else [a.name]
    if not a.all and not a.name:
        ap.error("give a subject name or --all")
    for nm in names:
        out = (
            Path(a.out)
            if (a.out and not a.all)
            else Path(a.out_dir) / f"{build_subject(nm).name}.glb"
        )
        p = make_subject(nm, out)
        print(f"wrote {p} ({p.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
