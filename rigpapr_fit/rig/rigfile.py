"""Bring your own rig: the RigNet / Puppeteer / MagicArticulate text format (read and write) and
skinned glTF / USD files, transferred onto a cloud's points.

Text format, one record per line (``#`` comments and blank lines ignored)::

    joints <name> <x> <y> <z>
    root <name>
    hier <parent> <child>
    skin <vertex> <joint> <w> [<joint> <w> ...]

``skin`` vertex indices refer to the points the rig was made for (the cloud's own points, or a
mesh given separately). Joint names must not contain white space.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rigpapr_io.atomic import atomic_write_text
from rigpapr_io.errors import FormatError, InputError

from .settings import RigSettings


@dataclass
class FileRig:
    """A rig read from a file: names [J], parents [J] (root first, parents before children),
    positions [J, 3] float64, weights [V, J] float64 dense or None (no skin in the file),
    vertices [V, 3] or None: the points the weights belong to when the file has them."""

    names: list
    parents: np.ndarray
    positions: np.ndarray
    weights: np.ndarray | None = None
    vertices: np.ndarray | None = None


def _order_tree(names: list, parent_of: dict, root: str, path) -> list:
    """The file's joint order when it already lists the root first and parents before children;
    else a depth-first order from the root (children in file order)."""
    pos = {n: i for i, n in enumerate(names)}
    if (
        names[0] == root
        and len(parent_of) == len(names) - 1
        and all(pos[p] < pos[c] for c, p in parent_of.items())
    ):
        return list(names)
    children: dict[str, list] = {n: [] for n in names}
    for c, p in parent_of.items():
        children[p].append(c)
    order, stack = [], [root]
    while stack:
        n = stack.pop(0)
        order.append(n)
        stack = sorted(children[n], key=names.index) + stack
    if len(order) != len(names):
        missing = sorted(set(names) - set(order))
        raise FormatError(path, f"joints not connected to the root '{root}': {missing[:5]}", "hier")
    return order


def read_rignet(path) -> FileRig:
    """Read a RigNet-style text rig (joints/root/hier/skin)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "file does not exist")
    pos: dict[str, np.ndarray] = {}
    names: list[str] = []
    root = None
    parent_of: dict[str, str] = {}
    skin: list[tuple[int, list]] = []
    for ln, line in enumerate(path.read_text().splitlines(), 1):
        tok = line.split("#", 1)[0].split()
        if not tok:
            continue
        kind, args = tok[0], tok[1:]
        try:
            if kind == "joints":
                if len(args) != 4:
                    raise ValueError("expected 'joints <name> x y z'")
                if args[0] in pos:
                    raise ValueError(f"joint '{args[0]}' defined twice")
                xyz = np.array([float(a) for a in args[1:]])
                if not np.all(np.isfinite(xyz)):
                    raise ValueError("non-finite coordinate")
                pos[args[0]] = xyz
                names.append(args[0])
            elif kind == "root":
                if len(args) != 1:
                    raise ValueError("expected 'root <name>'")
                root = args[0]
            elif kind == "hier":
                if len(args) != 2:
                    raise ValueError("expected 'hier <parent> <child>'")
                if args[1] in parent_of:
                    raise ValueError(f"joint '{args[1]}' has two parents")
                parent_of[args[1]] = args[0]
            elif kind == "skin":
                if len(args) < 3 or len(args) % 2 != 1:
                    raise ValueError("expected 'skin <vertex> <joint> <w> [<joint> <w> ...]'")
                skin.append(
                    (int(args[0]), [(args[i], float(args[i + 1])) for i in range(1, len(args), 2)])
                )
            else:
                raise ValueError(f"unknown record '{kind}' (expected joints, root, hier or skin)")
        except ValueError as exc:
            raise FormatError(path, f"line {ln}: {exc}", kind) from None
    if not names:
        raise FormatError(path, "no 'joints' records", "joints")
    if root is None:
        raise FormatError(path, "no 'root' record", "root")
    for n in [root, *parent_of, *parent_of.values()]:
        if n not in pos:
            raise FormatError(
                path, f"joint '{n}' is used but not defined by a 'joints' record", "hier"
            )
    if root in parent_of:
        raise FormatError(path, f"the root '{root}' has a parent", "hier")
    order = _order_tree(names, parent_of, root, path)
    index = {n: i for i, n in enumerate(order)}
    parents = np.array([-1 if n == root else index[parent_of[n]] for n in order], np.int64)
    positions = np.stack([pos[n] for n in order])
    weights = None
    if skin:
        nv = max(v for v, _ in skin) + 1
        weights = np.zeros((nv, len(order)))
        for v, pairs in skin:
            if v < 0:
                raise FormatError(path, f"negative vertex index {v}", "skin")
            for j, w in pairs:
                if j not in index:
                    raise FormatError(path, f"skin of vertex {v} names unknown joint '{j}'", "skin")
                if not (np.isfinite(w) and w >= 0):
                    raise FormatError(
                        path, f"skin of vertex {v}: weight {w} must be finite and >= 0", "skin"
                    )
                weights[v, index[j]] += w
        s = weights.sum(1)
        if np.any(s <= 0):
            raise FormatError(
                path,
                f"vertex {int(np.flatnonzero(s <= 0)[0])} has no skin record or zero weight",
                "skin",
            )
        weights /= s[:, None]
    return FileRig(order, parents, positions, weights)


def format_rignet(names, parents, positions, weights=None, threshold: float = 1e-4) -> str:
    """The text of a RigNet rig; weights [V, J] (optional) are written per vertex above ``threshold``
    (renormalised when read)."""
    names = [str(n) for n in names]
    for n in names:
        if not n or any(ch.isspace() for ch in n):
            raise InputError(
                f"names: joint name {n!r} cannot be written to a RigNet file (empty or white space)"
            )
    positions = np.asarray(positions, np.float64)
    lines = [f"joints {n} {x:.9g} {y:.9g} {z:.9g}" for n, (x, y, z) in zip(names, positions)]
    lines.append(f"root {names[int(np.flatnonzero(np.asarray(parents) < 0)[0])]}")
    lines += [f"hier {names[int(p)]} {names[c]}" for c, p in enumerate(parents) if p >= 0]
    if weights is not None:
        w = np.asarray(weights, np.float64)
        for v in range(len(w)):
            js = np.flatnonzero(w[v] > threshold)
            if len(js) == 0:
                js = [int(np.argmax(w[v]))]
            lines.append("skin " + str(v) + "".join(f" {names[j]} {w[v, j]:.9g}" for j in js))
    return "\n".join(lines) + "\n"


def write_rignet(path, names, parents, positions, weights=None, threshold: float = 1e-4) -> Path:
    """Write a RigNet rig atomically (see ``format_rignet``)."""
    atomic_write_text(path, format_rignet(names, parents, positions, weights, threshold))
    return Path(path)


def read_rig_file(path) -> FileRig:
    """A rig from a RigNet text file (``.txt``/``.rig``) or a skinned asset (``.glb``/``.gltf``/``.usd*``
    via ``rigpapr_io.load``: joints at the bind pose, the asset's points and their weights)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".txt", ".rig"):
        return read_rignet(path)
    import rigpapr_io

    asset = rigpapr_io.load(path)
    sk = asset.skeleton
    return FileRig(
        list(sk.names),
        sk.parents.astype(np.int64),
        sk.bind_matrices[:, :3, 3].copy(),
        asset.skin.dense(sk.num_joints).astype(np.float64),
        asset.points.positions.astype(np.float64),
    )


def transfer_rig(rig: FileRig, points, settings: RigSettings | None = None, vertices=None):
    """A RigResult for the cloud ``points`` [N, 3] from a file rig.

    Weights: taken as they are when the rig's vertices are the cloud's points (same count and,
    when known, same positions), else moved to the points by k-NN IDW (k = settings.idw_k) from
    ``vertices`` [V, 3] (or the rig's own); a rig without weights is skinned by bone heat."""
    from .autorig import RigResult, skin_skeleton
    from .proxy import check_points

    settings = settings or RigSettings()
    p = check_points(points, 1, "points")
    verts = rig.vertices if vertices is None else np.asarray(vertices, np.float64)
    if rig.weights is None:
        w = skin_skeleton(p, rig.positions, rig.parents, settings)
    elif verts is None:
        if len(rig.weights) != len(p):
            raise InputError(
                f"rig: the file skins {len(rig.weights)} vertices but the cloud has {len(p)} points; "
                "give the mesh the skin refers to (vertices)"
            )
        w = rig.weights
    elif len(verts) != len(rig.weights):
        raise InputError(f"vertices: {len(verts)} vertices for a skin of {len(rig.weights)}")
    elif len(verts) == len(p) and np.allclose(
        verts, p, atol=1e-6 * max(1.0, float(np.abs(p).max()))
    ):
        w = rig.weights
    else:
        from .weights import idw_transfer

        w = idw_transfer(verts, rig.weights, p, settings.idw_k, settings.idw_power)
    w = np.clip(w, 0, None)
    w = (w / w.sum(1, keepdims=True)).astype(np.float32)
    has = np.zeros(len(rig.names), bool)
    has[rig.parents[1:]] = True
    kind = ["root"] + ["leaf" if not has[j] else "bend" for j in range(1, len(rig.names))]
    return RigResult(
        list(rig.names),
        rig.parents.copy(),
        rig.positions.copy(),
        w,
        np.zeros((0, 3)),
        np.zeros((0, 3), np.int64),
        kind,
        np.ones(len(p), bool),
        settings,
        {},
    )
