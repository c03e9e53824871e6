"""``validate`` for glTF: the Khronos validator plus an independent evaluation of the file's skinning.

Written apart from the reader and the writer on purpose: it parses the file with pygltflib, reads
accessors with its own code, samples animation channels with the shared glTF evaluator
(``animation.sample_channel``, itself checked against scipy), builds node world matrices from the scene roots
(non-joint ancestors included), joint matrices = world @ inverseBindMatrix as an engine does, and
skins the skinned primitive's POSITION with every JOINTS_n/WEIGHTS_n set. The result is compared with
the project's FK + LBS of the loaded asset (``asset.pose`` at key times, ``pose_at_time`` between
keys), relative to the size of the cloud.
"""

from __future__ import annotations

import base64
import json
import subprocess
from pathlib import Path

import numpy as np
import torch

from ..asset import pose_at_time
from ..errors import FormatError, RigPaprError
from ..untrusted import resolve_uri
from ..kinematics import lbs
from ..node_tools import GLTF_VALIDATOR, GLTF_VALIDATOR_VERSION, find_package, missing
from ..validation import Problem, ValidationReport
from ..transforms import quat_to_matrix, xyzw_to_wxyz
from .animation import sample_channel
from .read import load
from .schema import COMPONENT_DTYPES, EXTRAS_KEY, TYPE_SIZES, proxy_weights

__all__ = ["validate", "independent_check", "run_khronos_validator", "khronos_available"]


class _File:
    def __init__(self, path: Path):
        import pygltflib

        self.g = pygltflib.GLTF2().load(str(path))
        self.path = path
        self.bufs = []
        for i, b in enumerate(self.g.buffers):
            if b.uri is None:
                self.bufs.append(self.g.binary_blob())
            elif b.uri.startswith("data:"):
                self.bufs.append(base64.b64decode(b.uri.split(",", 1)[1]))
            else:
                self.bufs.append(
                    resolve_uri(path, b.uri, f"/buffers/{i}/uri", "buffer").read_bytes()
                )

    def acc(self, i: int) -> np.ndarray:
        """Accessor i as float64 [count, n] (MAT4: [count, 4, 4] with rows as rows)."""
        a = self.g.accessors[i]
        dt = np.dtype(COMPONENT_DTYPES[a.componentType]).newbyteorder("<")
        n = TYPE_SIZES[a.type]
        if a.bufferView is None:
            out = np.zeros((a.count, n), np.float64)
        else:
            out = self._rows(a.bufferView, a.byteOffset or 0, a.count, dt, n)
        if (
            a.sparse is not None
        ):  # sparse substitution: values replace the rows at strictly increasing indices
            sp = a.sparse
            it = np.dtype(
                {5121: np.uint8, 5123: np.uint16, 5125: np.uint32}[sp.indices.componentType]
            ).newbyteorder("<")
            idx = self._rows(
                sp.indices.bufferView, sp.indices.byteOffset or 0, sp.count, it, 1, packed=True
            )[:, 0]
            out[idx.astype(np.int64)] = self._rows(
                sp.values.bufferView, sp.values.byteOffset or 0, sp.count, dt, n, packed=True
            )
        if a.normalized and dt.kind in "iu":
            out = np.maximum(out / np.iinfo(dt).max, -1.0)
        if a.type == "MAT4":
            out = out.reshape(-1, 4, 4).transpose(0, 2, 1)
        return out

    def _rows(
        self, view_index: int, offset: int, count: int, dt, n: int, packed: bool = False
    ) -> np.ndarray:
        """``count`` elements of ``n`` x ``dt`` from a bufferView, as float64 [count, n] (``packed``: no stride)."""
        v = self.g.bufferViews[view_index]
        stride = dt.itemsize * n if packed or not v.byteStride else v.byteStride
        base = (v.byteOffset or 0) + offset
        raw = np.frombuffer(self.bufs[v.buffer], np.uint8)
        rows = base + stride * np.arange(count)[:, None] + np.arange(dt.itemsize * n)[None]
        return raw[rows].copy().view(dt).reshape(count, n).astype(np.float64)


def _sample(f: _File, anim, sampler_index: int, t: float, path: str):
    """One channel's value at time ``t`` (rotations wxyz)."""
    s = anim.samplers[sampler_index]
    keys = f.acc(s.input)[:, 0]
    out = f.acc(s.output)
    if path == "rotation":
        out = xyzw_to_wxyz(out)
    return sample_channel(
        keys, out, s.interpolation or "LINEAR", np.array([t], np.float64), path == "rotation"
    )[0]


def _world(f: _File, anim, t: float | None) -> dict:
    g = f.g
    over: dict = {}
    if anim is not None:
        for ch in anim.channels:
            if (
                ch.target.path in ("translation", "rotation", "scale")
                and ch.target.node is not None
            ):
                over[(ch.target.node, ch.target.path)] = _sample(
                    f, anim, ch.sampler, t, ch.target.path
                )
    world: dict = {}

    def local(i):
        n = g.nodes[i]
        if n.matrix is not None and (i, "rotation") not in over and (i, "translation") not in over:
            return np.asarray(n.matrix, np.float64).reshape(4, 4).T
        tr = over.get((i, "translation"), np.asarray(n.translation or [0, 0, 0], np.float64))
        q = over.get((i, "rotation"), xyzw_to_wxyz(n.rotation or [0, 0, 0, 1]))
        sc = over.get((i, "scale"), np.asarray(n.scale or [1, 1, 1], np.float64))
        m = np.eye(4)
        m[:3, :3] = quat_to_matrix(q) * sc[None, :]
        m[:3, 3] = tr
        return m

    stack = [(r, np.eye(4)) for r in g.scenes[g.scene or 0].nodes]
    while stack:
        i, parent = stack.pop()
        world[i] = parent @ local(i)
        stack.extend((c, world[i]) for c in (g.nodes[i].children or []))
    return world


def _skin_prims(f: _File, prims, world: dict, skin) -> np.ndarray:
    ibm = (
        f.acc(skin.inverseBindMatrices)
        if skin.inverseBindMatrices is not None
        else np.tile(np.eye(4), (len(skin.joints), 1, 1))
    )
    mats = np.stack([world[j] for j in skin.joints]) @ ibm
    out = []
    for pos, sets in prims:
        acc = np.zeros((len(pos), 4, 4))
        for j, w in sets:
            for k in range(4):
                acc += w[:, k, None, None] * mats[j[:, k].astype(np.int64)]
        out.append(np.einsum("nij,nj->ni", acc[:, :3, :3], pos) + acc[:, :3, 3])
    return np.concatenate(out)


def _attr(prim, name):
    return getattr(prim.attributes, name, None)


def _prim_data(f: _File, prim):
    """(POSITION [n, 3], [(JOINTS_s [n, 4], WEIGHTS_s [n, 4]) for every set s])."""
    sets, s = [], 0
    while _attr(prim, f"JOINTS_{s}") is not None:
        sets.append((f.acc(_attr(prim, f"JOINTS_{s}")), f.acc(_attr(prim, f"WEIGHTS_{s}"))))
        s += 1
    return f.acc(prim.attributes.POSITION), sets


def _worse(a, b):
    """max() in which NaN wins (a NaN error is a failed check, never 0)."""
    if a is None:
        return b
    if np.isnan(a) or np.isnan(b):
        return float("nan")
    return max(a, b)


def independent_check(
    path, asset, report: ValidationReport, *, times_per_clip: int = 3, tolerance: float = 1e-5
) -> None:
    """Append the independent evaluation's figures (and an error when above ``tolerance`` or not a number)
    to ``report``. A file the evaluation cannot follow (a structure the reader tolerated) is an error
    in the report, never an exception."""
    try:
        _independent_check(path, asset, report, times_per_clip=times_per_clip, tolerance=tolerance)
    except RigPaprError as exc:
        report.error(getattr(exc, "field", None) or "", f"independent check: {exc}")
    except Exception as exc:  # noqa: BLE001 -- pygltflib and numpy raise what they like on odd files
        report.error(
            "", f"the independent check cannot evaluate this file: {type(exc).__name__}: {exc}"
        )


def _independent_check(
    path, asset, report: ValidationReport, *, times_per_clip: int, tolerance: float
) -> None:
    path = Path(path)
    try:
        f = _File(path)
    except RigPaprError:
        raise
    except Exception as exc:  # pygltflib raises what it likes on broken files
        report.error("", f"pygltflib cannot parse the file for the independent check: {exc}")
        return
    g = f.g
    ext = (g.extras or {}).get(EXTRAS_KEY) if isinstance(g.extras, dict) else None
    skin = g.skins[0]
    if ext is not None:
        prim_list = [g.meshes[ext["points"]["mesh"]].primitives[0]]
        anim_index = [c["animation"] for c in ext["animations"]]
    else:
        prim_list = [
            p
            for i, n in enumerate(g.nodes)
            if n.skin == 0 and n.mesh is not None
            for p in g.meshes[n.mesh].primitives
        ]
        anim_index = list(range(len(g.animations)))
    prims = [_prim_data(f, p) for p in prim_list]
    pos0 = asset.points.positions.astype(np.float64)
    size = float(np.linalg.norm(pos0.max(0) - pos0.min(0))) or 1.0
    # the rest pose (node TRS, no animation) vs the project's LBS under the skeleton's rest
    sk = asset.skeleton
    rest = asset.pose_with(sk.rest_rotations, sk.rest_translations[0], axis_angle=False)
    rest_err = float(np.abs(_skin_prims(f, prims, _world(f, None, None), skin) - rest).max()) / size
    report.checks["independent.rest_rel_err"] = rest_err
    if not rest_err <= tolerance:  # NaN fails too
        report.error(
            "/nodes",
            f"independent glTF skinning of the rest pose differs from the project's LBS by "
            f"{rest_err:.3g} (relative to the cloud's size) > {tolerance:g}",
        )
    worst, n_key, n_between = 0.0, 0, 0
    proxy_worst = None
    for ci, (clip, ai) in enumerate(zip(asset.animations, anim_index)):
        anim = g.animations[ai]
        keys = (
            np.unique(np.concatenate([f.acc(s.input)[:, 0] for s in anim.samplers]))
            if anim.samplers
            else np.zeros(1)
        )
        frames = sorted({0, clip.num_frames // 2, clip.num_frames - 1})[: max(1, times_per_clip)]
        todo = [(fr / clip.fps, fr) for fr in frames]
        for fr in (
            frames
        ):  # between two keys: only where no original key lies strictly inside the frame interval
            if fr + 1 < clip.num_frames:
                lo, hi = fr / clip.fps, (fr + 1) / clip.fps
                if not np.any((keys > lo + 1e-6) & (keys < hi - 1e-6)):
                    todo.append(((fr + 0.37) / clip.fps, None))
        cw = 0.0
        for t, fr in todo:
            world = _world(f, anim, t)
            ind = _skin_prims(f, prims, world, skin)
            ours = asset.pose(fr, ci) if fr is not None else pose_at_time(asset, ci, t)
            err = float(np.abs(ind - ours).max()) / size
            cw = _worse(cw, err)
            if fr is None:
                n_between += 1
            else:
                n_key += 1
            if ext is not None and ext.get("proxy") and fr is not None:
                proxy_worst = _worse(
                    proxy_worst, _proxy_err(f, g, ext, world, skin, asset, ci, fr, size)
                )
        report.checks[f"independent.{clip.name}.max_rel_err"] = cw
        worst = _worse(worst, cw)
    report.checks["independent.max_rel_err"] = worst if asset.animations else None
    report.checks["independent.key_times"] = n_key
    report.checks["independent.between_key_times"] = n_between
    if proxy_worst is not None:
        report.checks["independent.proxy_max_rel_err"] = proxy_worst
    if not worst <= tolerance:
        report.error(
            "/skins/0",
            f"independent glTF skinning differs from the project's LBS by {worst:.3g} "
            f"(relative to the cloud's size) > {tolerance:g}",
        )
    if proxy_worst is not None and not proxy_worst <= tolerance:
        report.error(
            f"/meshes/{ext['proxy']['mesh']}",
            f"proxy octahedron centroids differ from the project's "
            f"top-4 LBS by {proxy_worst:.3g} > {tolerance:g}",
        )


def _proxy_err(f, g, ext, world, skin, asset, ci, fr, size) -> float:
    """Skin the proxy independently; its octahedron centroids vs the project's LBS with the proxy's
    top-4 renormalized weights of the linked points."""
    prim = g.meshes[ext["proxy"]["mesh"]].primitives[0]
    pos, sets = _prim_data(f, prim)
    verts = _skin_prims(f, [(pos, sets)], world, skin)
    link = f.acc(_attr(prim, ext["proxy"]["pointIndexAttribute"]))
    idx = (link[::6, 0] + link[::6, 1] * (1 << 24)).astype(np.int64)
    cent = verts.reshape(-1, 6, 3).mean(1)
    j4, w4 = proxy_weights(asset, idx)
    ref = lbs(
        torch.as_tensor(asset.points.positions[idx]),
        torch.as_tensor(j4),
        torch.as_tensor(w4),
        torch.as_tensor(asset.skinning_matrices(fr, ci), dtype=torch.float32),
    ).numpy()
    return float(np.abs(cent - ref).max()) / size


# ----------------------------------------------------------------------------- Khronos validator
KHRONOS_SCRIPT = Path(__file__).resolve().with_name("khronos_validate.mjs")


def khronos_available() -> str | None:
    """None when the Khronos validator can run, else why not (with the fix); see ``rigpapr_io.node_tools``."""
    return missing(GLTF_VALIDATOR, GLTF_VALIDATOR_VERSION)


def run_khronos_validator(path, max_issues: int = 200, timeout: float = 600.0) -> dict:
    """The Khronos glTF-Validator's report (its JSON) for ``path``; raises FormatError if it cannot run."""
    why = khronos_available()
    if why:
        raise FormatError(path, f"cannot run the Khronos glTF validator: {why}")
    modules = find_package(GLTF_VALIDATOR).parent
    proc = subprocess.run(
        ["node", str(KHRONOS_SCRIPT), str(modules), str(Path(path).resolve()), str(max_issues)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if proc.returncode != 0:
        raise FormatError(
            path,
            f"the Khronos validator failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}",
        )
    return json.loads(proc.stdout)


# ----------------------------------------------------------------------------- validate
def validate(
    path,
    *,
    khronos: bool | None = None,
    require_official: bool = False,
    times_per_clip: int = 3,
    tolerance: float = 1e-5,
) -> ValidationReport:
    """Khronos validator + an independent evaluation of nodes, skin and animation (``independent_check``).

    khronos: True = required (an error when it cannot run), None = run when available (a warning
    otherwise), False = skip. require_official: the Khronos validator must run (as khronos=True; with
    khronos=False an error). Whether it ran is in ``report.official["gltf-validator"]``. The
    independent skinning of the file must match the project's LBS of the loaded asset to ``tolerance``
    relative to the cloud's size, at key times and between keys."""
    path = Path(path)
    report = ValidationReport(str(path))
    if khronos is False:
        report.not_run(
            "gltf-validator", "switched off (khronos=False)", require_official, asked_off=True
        )
    else:
        why = khronos_available()
        if why:
            report.not_run("gltf-validator", why, bool(khronos) or require_official)
        else:
            res = run_khronos_validator(path)
            report.official["gltf-validator"] = None
            sev = {0: "error", 1: "warning", 2: "info", 3: "info"}
            issues = res.get("issues", {})
            for m in issues.get("messages", []):
                report.problems.append(
                    _problem(
                        sev.get(m.get("severity"), "error"),
                        m.get("pointer", ""),
                        f"{m.get('code')}: {m.get('message')}",
                    )
                )
            for k in ("numErrors", "numWarnings", "numInfos", "numHints"):
                report.checks[f"khronos.{k}"] = issues.get(k, 0)
    try:
        asset = load(path)
    except RigPaprError as exc:
        report.error(
            getattr(exc, "field", None) or "", f"the rigpapr reader refused the file: {exc}"
        )
        return report
    independent_check(path, asset, report, times_per_clip=times_per_clip, tolerance=tolerance)
    return report


def _problem(severity, where, message):
    return Problem(severity, where, message, "gltf-validator")
