"""Read a skinned glTF 2.0 file as plain arrays: the bind-pose mesh, its per-vertex skin, the
joint tree and its clips, and evaluate a clip with the file's own LBS.

This is the scoring side of the auto-rig (an artist's rig such as the Fox's) and the
bring-your-own-rig path for generic skinned glTFs that are not RigPAPR assets. Conversion to
the project's conventions happens here: glTF stores column-major column-vector matrices and
``(x, y, z, w)`` quaternions; everything returned is column-vector, row-major numpy and wxyz.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rigpapr_io.errors import FormatError
from rigpapr_io.gltf.animation import sample_channel
from rigpapr_io.transforms import compose_trs, decompose_trs, xyzw_to_wxyz

_COMPONENT = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


@dataclass
class GltfClip:
    """One glTF animation: per animated node, sampled channels.

    channels: list of (node, path, times [T], values [T, C] (CUBICSPLINE: [3T, C], in-tangent, value,
    out-tangent per key), interpolation) with rotations wxyz."""

    name: str
    channels: list
    duration: float


@dataclass
class GltfSkin:
    """A skinned mesh at its bind pose.

    vertices [V, 3] float64 (bind space); faces [F, 3] int64; weights [V, J] float64 dense, rows sum 1;
    joint_names [J]; parents [J] int64 (indices into the joint list, -1 for joints whose parent node
    is not a joint), ordered parents before children; bind_matrices [J, 4, 4] float64 world transforms
    at bind (inverse of the inverse bind matrices); joint_nodes [J] the glTF node of each joint."""

    path: str
    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    joint_names: list
    parents: np.ndarray
    bind_matrices: np.ndarray
    joint_nodes: list
    node_parents: list = field(default_factory=list)
    node_trs: list = field(default_factory=list)
    clips: list = field(default_factory=list)

    @property
    def joint_positions(self) -> np.ndarray:
        """[J, 3] world joint positions at bind."""
        return self.bind_matrices[:, :3, 3].copy()

    def clip(self, name: str) -> GltfClip:
        for c in self.clips:
            if c.name == name:
                return c
        raise FormatError(
            self.path,
            f"no animation named {name!r}; animations: {[c.name for c in self.clips]}",
            "animations",
        )

    def skinning_matrices(self, clip: GltfClip | None, t: float) -> np.ndarray:
        """[J, 4, 4] world_j(t) @ inv(bind_j) at time ``t`` seconds of ``clip`` (None: the rest pose)."""
        trs = [list(x) for x in self.node_trs]  # per node [t, q(wxyz), s]
        if clip is not None:
            for node, path, times, values, interp in clip.channels:
                idx = {"translation": 0, "rotation": 1, "scale": 2}[path]
                trs[node][idx] = sample_channel(
                    times,
                    values,
                    interp,
                    np.array([t], np.float64),
                    path == "rotation",
                    key_snap=0.0,
                )[0]
        world = [None] * len(trs)

        def w(n):
            if world[n] is None:
                local = compose_trs(*trs[n])
                p = self.node_parents[n]
                world[n] = local if p < 0 else w(p) @ local
            return world[n]

        mats = np.stack([w(n) for n in self.joint_nodes])
        return mats @ np.linalg.inv(self.bind_matrices)


def _accessor(g, blob: bytes, index: int, path) -> np.ndarray:
    acc = g.accessors[index]
    if acc.bufferView is None:
        raise FormatError(
            path,
            f"accessor {index} has no bufferView (sparse accessors are not supported)",
            "accessors",
        )
    bv = g.bufferViews[acc.bufferView]
    dt = np.dtype(_COMPONENT[acc.componentType])
    nc = _NCOMP[acc.type]
    stride = bv.byteStride or dt.itemsize * nc
    start = (bv.byteOffset or 0) + (acc.byteOffset or 0)
    raw = np.frombuffer(
        blob, dtype=np.uint8, count=stride * (acc.count - 1) + dt.itemsize * nc, offset=start
    )
    rows = np.lib.stride_tricks.as_strided(
        raw, shape=(acc.count, dt.itemsize * nc), strides=(stride, 1)
    )
    out = np.ascontiguousarray(rows).view(dt).reshape(acc.count, nc)
    if acc.normalized:
        out = out.astype(np.float64) / np.iinfo(dt).max
    return out


def _blob(g, path: Path) -> bytes:
    if len(g.buffers) != 1:
        raise FormatError(path, f"expected one buffer, found {len(g.buffers)}", "buffers")
    data = g.binary_blob()
    if data is None:
        uri = g.buffers[0].uri or ""
        if uri.startswith("data:"):
            import base64

            data = base64.b64decode(uri.split(",", 1)[1])
        else:
            from rigpapr_io.untrusted import resolve_uri

            data = resolve_uri(path, uri, "buffers/0/uri").read_bytes()
    return data


def read_gltf_skin(path, skin: int = 0) -> GltfSkin:
    """Read skin ``skin`` of a glTF/GLB file and the first mesh bound to it (all its primitives)."""
    import pygltflib

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "file does not exist")
    try:
        g = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises plain exceptions on malformed files
        raise FormatError(path, f"not a readable glTF file: {exc}") from None
    if not g.skins or skin >= len(g.skins):
        raise FormatError(
            path, f"the file has {len(g.skins or [])} skins; skin {skin} requested", "skins"
        )
    blob = _blob(g, path)
    sk = g.skins[skin]
    mesh_nodes = [n for n in g.nodes if n.skin == skin and n.mesh is not None]
    if not mesh_nodes:
        raise FormatError(path, f"no mesh node uses skin {skin}", "nodes")
    verts, faces, weights = [], [], []
    joints = list(sk.joints)
    off = 0
    for prim in g.meshes[mesh_nodes[0].mesh].primitives:
        a = prim.attributes
        if a.JOINTS_0 is None or a.WEIGHTS_0 is None:
            raise FormatError(
                path, "a skinned primitive lacks JOINTS_0/WEIGHTS_0", "meshes.primitives.attributes"
            )
        v = _accessor(g, blob, a.POSITION, path).astype(np.float64)
        dense = np.zeros((len(v), len(joints)))
        n_set = 0  # every JOINTS_n / WEIGHTS_n set, as engines skin them
        while getattr(a, f"JOINTS_{n_set}", None) is not None:
            if getattr(a, f"WEIGHTS_{n_set}", None) is None:
                raise FormatError(
                    path, f"JOINTS_{n_set} without WEIGHTS_{n_set}", "meshes.primitives.attributes"
                )
            ji = _accessor(g, blob, getattr(a, f"JOINTS_{n_set}"), path).astype(np.int64)
            jw = _accessor(g, blob, getattr(a, f"WEIGHTS_{n_set}"), path).astype(np.float64)
            if ji.size and (ji.min() < 0 or ji.max() >= len(joints)):
                raise FormatError(
                    path,
                    f"JOINTS_{n_set} index {int(ji.max())} outside the skin's {len(joints)} joints",
                    "meshes.primitives.attributes",
                )
            np.add.at(dense, (np.arange(len(v))[:, None], ji), jw)
            n_set += 1
        if prim.indices is not None:
            f = _accessor(g, blob, prim.indices, path).reshape(-1, 3).astype(np.int64)
        else:
            f = np.arange(len(v)).reshape(-1, 3)
        verts.append(v)
        faces.append(f + off)
        weights.append(dense)
        off += len(v)
    w = np.concatenate(weights)
    s = w.sum(1, keepdims=True)
    if np.any(s <= 0):
        raise FormatError(
            path, f"vertex {int(np.flatnonzero(s <= 0)[0])} has no skin weight", "WEIGHTS_0"
        )
    w /= s
    if sk.inverseBindMatrices is not None:
        ibm = (
            _accessor(g, blob, sk.inverseBindMatrices, path)
            .astype(np.float64)
            .reshape(-1, 4, 4)
            .transpose(0, 2, 1)
        )
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    node_parents = [-1] * len(g.nodes)
    for i, n in enumerate(g.nodes):
        for c in n.children or []:
            node_parents[c] = i
    node_trs = []
    for n in g.nodes:
        if n.matrix is not None:
            try:
                node_trs.append(
                    list(decompose_trs(np.asarray(n.matrix, np.float64).reshape(4, 4).T))
                )
            except ValueError as exc:
                raise FormatError(path, f"node {n.name or ''!r}: {exc}", "nodes.matrix") from None
        else:
            t = np.asarray(n.translation or [0, 0, 0], np.float64)
            q = xyzw_to_wxyz(n.rotation or [0, 0, 0, 1])
            node_trs.append([t, q, np.asarray(n.scale or [1, 1, 1], np.float64)])
    # joint order: parents before children (stable by original index)
    jset = {nd: i for i, nd in enumerate(joints)}

    def jparent(nd):
        p = node_parents[nd]
        while p >= 0 and p not in jset:
            p = node_parents[p]
        return jset.get(p, -1)

    par = [jparent(nd) for nd in joints]
    order, seen = [], set()

    def visit(i):
        if i in seen:
            return
        if par[i] >= 0:
            visit(par[i])
        seen.add(i)
        order.append(i)

    for i in range(len(joints)):
        visit(i)
    remap = {old: new for new, old in enumerate(order)}
    parents = np.array([remap[par[i]] if par[i] >= 0 else -1 for i in order], np.int64)
    clips = []
    for an in g.animations or []:
        chans = []
        for ch in an.channels:
            if ch.target.node is None or ch.target.path not in ("translation", "rotation", "scale"):
                continue
            smp = an.samplers[ch.sampler]
            times = _accessor(g, blob, smp.input, path)[:, 0].astype(np.float64)
            vals = _accessor(g, blob, smp.output, path).astype(np.float64)
            if ch.target.path == "rotation":
                vals = xyzw_to_wxyz(vals)
            chans.append(
                (ch.target.node, ch.target.path, times, vals, smp.interpolation or "LINEAR")
            )
        dur = max((c[2][-1] for c in chans), default=0.0)
        clips.append(GltfClip(an.name or f"clip{len(clips)}", chans, float(dur)))
    names = [g.nodes[joints[i]].name or f"joint{joints[i]}" for i in order]
    return GltfSkin(
        str(path),
        np.concatenate(verts),
        np.concatenate(faces),
        w[:, order],
        names,
        parents,
        np.linalg.inv(ibm[order]),
        [joints[i] for i in order],
        node_parents,
        node_trs,
        clips,
    )


def lbs_numpy(points: np.ndarray, weights: np.ndarray, skin_mats: np.ndarray) -> np.ndarray:
    """Float64 dense LBS. points [N, 3]; weights [N, J]; skin_mats [J, 4, 4] -> [N, 3]."""
    m = np.einsum("nj,jab->nab", weights, skin_mats[:, :3, :])
    return np.einsum("nab,nb->na", m[:, :, :3], points) + m[:, :, 3]
