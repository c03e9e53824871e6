"""USD reader: a UsdSkel stage -> RiggedPointAsset (the layout: ``rigpapr_io.usd.schema``).

Files written by RigPAPR (``rigpapr:formatVersion`` on the default prim) are read strictly and
bit-exactly: native attributes are read, and the float32-exact copies under ``rigpapr:`` replace
them only when they agree (a DCC may have edited the native data; then the native data wins and a
warning says so). Foreign UsdSkel files are read leniently: the skinned Points (or else Mesh) prim,
its skeleton (Skeleton and geomBind transforms baked into the canonical space), every
SkelAnimation of the root (sparse ones filled from the rest pose) and the cameras.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..asset import (
    WEIGHT_SUM_TOL,
    Animation,
    PointCloud,
    Provenance,
    RendererState,
    RiggedPointAsset,
    Skeleton,
    Skin,
)
from ..camera import Camera
from ..errors import AssetError, FormatError
from ..transforms import compose_trs, decompose_trs
from .schema import (
    A_ASSET_NAME,
    A_BINDING_FRAME,
    A_CAM,
    A_CLIP_INDEX,
    A_CLIP_NAME,
    A_FEATURE_DIM,
    A_FORMAT_VERSION,
    A_FPS,
    A_JOINT_NAMES,
    A_NUM_FRAMES,
    A_PROVENANCE,
    A_RADIUS,
    A_REST_R,
    A_REST_S,
    A_REST_T,
    A_ROLE,
    A_R_DTYPES,
    A_R_NAMES,
    A_R_SETTINGS,
    A_R_WEIGHT,
    A_SCALES,
    FORMAT_VERSION,
    NS,
    PV_FEATURES,
    PV_INFLUENCE,
    ROLE_POINTS,
    ROLE_PROXY,
    WEIGHT_TYPES,
    intrinsics_from_lens,
    quatf_layout_to_wxyz,
)
from .stage import open_stage, require_pxr, tf_errors_as_format_errors

__all__ = ["UsdReadResult", "read", "load"]

_EYE4 = np.eye(4)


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


class _Reader:
    def __init__(self, path: Path):
        self.path = path
        self.warnings: list[str] = []

    # ---------------------------------------------------------------- helpers
    def fail(self, msg: str, where: str | None = None):
        raise FormatError(self.path, msg, where)

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)

    def get(self, prim, name: str, default=None, time=None):
        """Authored value of attribute ``name`` on ``prim`` (default time) or ``default``."""
        from pxr import Usd

        a = prim.GetAttribute(name)
        if not a or not a.HasAuthoredValue():
            return default
        v = a.Get(Usd.TimeCode.Default() if time is None else time)
        return default if v is None else v

    def array(self, value, dtype, where: str) -> np.ndarray:
        try:
            return np.array(value, dtype=dtype)
        except (TypeError, ValueError) as exc:
            self.fail(f"cannot read as {np.dtype(dtype).name} array: {exc}", where)

    # ---------------------------------------------------------------- main
    def open(self):
        return open_stage(self.path, self.warnings)

    def read(self) -> UsdReadResult:
        from pxr import Usd, UsdGeom, UsdSkel

        stage = self.stage = self.open()
        root = stage.GetDefaultPrim()
        if not root or not root.IsA(UsdSkel.Root):
            root = next((p for p in stage.Traverse() if p.IsA(UsdSkel.Root)), None)
        if root is None:
            if any(p.IsA(UsdSkel.Skeleton) for p in stage.Traverse()):
                self.fail("no UsdSkel.Root (SkelRoot) prim above the skeleton", "SkelRoot")
            self.fail("no skeleton: the file has no SkelRoot and no Skeleton prim", "Skeleton")
        self.root = root
        version = self.get(root, A_FORMAT_VERSION)
        self.ours = version is not None
        if self.ours and int(version) > FORMAT_VERSION:
            self.fail(
                f"written with format version {version}; this reader knows up to {FORMAT_VERSION}",
                f"{root.GetPath()}.{A_FORMAT_VERSION}",
            )

        skel_prims = [p for p in Usd.PrimRange(root) if p.IsA(UsdSkel.Skeleton)]
        if not skel_prims:
            self.fail("no skeleton: the SkelRoot holds no Skeleton prim", f"{root.GetPath()}")
        for sp in skel_prims:  # our topology errors first: UsdSkel would only drop the binding
            self.joint_topology(UsdSkel.Skeleton(sp))
        cache = UsdSkel.Cache()
        cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
        bindings = cache.ComputeSkelBindings(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
        points_prim = proxy_prim = skel = None
        cands = []
        for bnd in bindings:
            for sq in bnd.GetSkinningTargets():
                p = sq.GetPrim()
                role = self.get(p, A_ROLE)
                if role == ROLE_PROXY:
                    proxy_prim = p
                    continue
                rank = (
                    0
                    if role == ROLE_POINTS
                    else 1
                    if p.IsA(UsdGeom.Points)
                    else 2
                    if p.IsA(UsdGeom.Mesh)
                    else 9
                )
                if rank < 9:
                    cands.append((rank, str(p.GetPath()), p, sq, bnd.GetSkeleton()))
        if not cands:
            self.fail(
                "no UsdGeom.Points or Mesh prim is bound to a skeleton (UsdSkel.BindingAPI skel:skeleton "
                "with jointIndices/jointWeights)",
                f"{root.GetPath()}",
            )
        cands.sort(key=lambda c: c[:2])
        _, _, points_prim, sq, skel = cands[0]
        if len(cands) > 1:
            self.warn(f"{len(cands)} skinned prims; reading {points_prim.GetPath()} only")
        self.skel = skel
        skq = cache.GetSkelQuery(skel)
        if not skq:
            self.fail(
                "invalid skeleton (UsdSkel could not build a query for it)", str(skel.GetPath())
            )

        skeleton, tokens, skel_xf = self.read_skeleton(skel)
        pc, skin = self.read_points(points_prim, sq, skeleton, tokens, skel_xf)
        anims, clip_prims, clip_times = self.read_animations(skel, skq, skeleton, tokens, skel_xf)
        cameras = self.read_cameras(stage)
        renderer = self.read_renderer(root)
        prov = self.read_provenance(root)
        name = self.get(root, A_ASSET_NAME, root.GetName())
        up = UsdGeom.GetStageUpAxis(stage)
        if up not in ("Y", "Z"):
            self.warn(f"upAxis {up!r} not understood; using Y")
            up = "Y"
        mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
        try:
            asset = RiggedPointAsset(
                pc, skeleton, skin, anims, renderer, cameras, prov, str(name), up, mpu
            )
        except AssetError as exc:
            self.fail(str(exc).removeprefix(f"{exc.field}: "), exc.field)
        return UsdReadResult(
            asset,
            self.warnings,
            not self.ours,
            str(skel.GetPath()),
            str(points_prim.GetPath()),
            str(proxy_prim.GetPath()) if proxy_prim else None,
            clip_prims,
            clip_times,
        )

    # ---------------------------------------------------------------- skeleton
    def joint_topology(self, skel):
        """(joint path tokens, parents [B] int32), checked: unique, parents first, one root."""
        where = str(skel.GetPrim().GetPath())
        tokens = [str(t) for t in (skel.GetJointsAttr().Get() or [])]
        b = len(tokens)
        if b == 0:
            self.fail("the skeleton has no joints", f"{where}.joints")
        if len(set(tokens)) != b:
            dup = sorted({t for t in tokens if tokens.count(t) > 1})
            self.fail(
                f"joint paths repeat (a joint cannot be its own ancestor): {dup[:3]}",
                f"{where}.joints",
            )
        index = {t: i for i, t in enumerate(tokens)}
        parents = np.full(b, -1, np.int32)
        for i, t in enumerate(tokens):
            parent = t.rsplit("/", 1)[0] if "/" in t else None
            while parent is not None and parent not in index:  # UsdSkel: nearest listed ancestor
                parent = parent.rsplit("/", 1)[0] if "/" in parent else None
            if parent is not None:
                parents[i] = index[parent]
                if parents[i] >= i:
                    self.fail(
                        f"joint {i} '{t}' comes before its parent '{parent}' (index {parents[i]}); joints "
                        "must be ordered parents first (a cycle or mis-ordered joint list)",
                        f"{where}.joints",
                    )
        roots = np.flatnonzero(parents < 0)
        if len(roots) != 1:
            self.fail(
                f"exactly one root joint expected, found {len(roots)}: {[tokens[r] for r in roots[:4]]}",
                f"{where}.joints",
            )
        return tokens, parents

    def read_skeleton(self, skel):
        from pxr import Usd, UsdGeom

        sp = skel.GetPrim()
        where = str(sp.GetPath())
        tokens, parents = self.joint_topology(skel)
        b = len(tokens)
        names = self.joint_names(sp, tokens)

        bind_v = skel.GetBindTransformsAttr().Get()
        if bind_v is None or len(bind_v) != b:
            self.fail(
                f"bindTransforms must hold {b} matrices, found {0 if bind_v is None else len(bind_v)}",
                f"{where}.bindTransforms",
            )
        bind = np.swapaxes(self.array(bind_v, np.float64, f"{where}.bindTransforms"), 1, 2).copy()
        xf = UsdGeom.Xformable(sp)
        skel_xf = np.asarray(
            xf.ComputeLocalToWorldTransform(Usd.TimeCode.EarliestTime()), dtype=np.float64
        ).T
        if not np.array_equal(skel_xf, _EYE4):
            if self.ours:
                self.warn(
                    f"{where} has a non-identity transform (edited?); it is baked into the root joint and bind pose"
                )
            if xf.TransformMightBeTimeVarying():
                self.warn(
                    f"{where}: the Skeleton's transform is animated; only its first value is used"
                )
            bind = skel_xf @ bind

        rest_v = skel.GetRestTransformsAttr().Get()
        if rest_v is not None and len(rest_v) == b:
            rest_native = np.swapaxes(
                self.array(rest_v, np.float64, f"{where}.restTransforms"), 1, 2
            )
        else:
            if self.ours or rest_v is not None:
                self.warn(
                    f"{where}.restTransforms missing or of the wrong length; rest pose taken from bindTransforms"
                )
            rest_native = bind.copy()
            rest_native[1:] = np.linalg.inv(bind[parents[1:]]) @ bind[1:]
            if not np.array_equal(skel_xf, _EYE4):
                rest_native[0] = np.linalg.inv(skel_xf) @ rest_native[0]
        rt, rr, rs = self.exact_rest(sp, rest_native, b)
        if rt is None:
            try:
                t, q, s = decompose_trs(rest_native)
            except ValueError as exc:
                self.fail(str(exc), f"{where}.restTransforms")
            rt, rr, rs = t.astype(np.float32), q.astype(np.float32), s.astype(np.float32)
        if not np.array_equal(skel_xf, _EYE4):
            rt, rr, rs = self.bake_root(skel_xf, rt, rr, rs, f"{where}.restTransforms")
        try:
            skeleton = Skeleton(names, parents, rt, rr, rs, bind)
        except AssetError as exc:
            self.fail(str(exc).removeprefix(f"{exc.field}: "), exc.field)
        return skeleton, tokens, skel_xf

    def joint_names(self, sp, tokens) -> list[str]:
        b = len(tokens)
        for attr in (A_JOINT_NAMES, "jointNames"):
            v = self.get(sp, attr)
            if v is not None:
                names = [str(x) for x in v]
                if len(names) == b and len(set(names)) == b:
                    return names
                self.warn(
                    f"{sp.GetPath()}.{attr} has {len(names)} entries (or repeats) for {b} joints; ignored"
                )
        leaves = [t.rsplit("/", 1)[-1] for t in tokens]
        return leaves if len(set(leaves)) == b else list(tokens)

    def exact_rest(self, sp, rest_native: np.ndarray, b: int):
        """The exact float32 rest TRS copies if present and consistent with restTransforms, else (None,)*3."""
        vals = [self.get(sp, a) for a in (A_REST_T, A_REST_R, A_REST_S)]
        if any(v is None for v in vals):
            return None, None, None
        t = self.array(vals[0], np.float32, f"{sp.GetPath()}.{A_REST_T}")
        q = quatf_layout_to_wxyz(self.array(vals[1], np.float32, f"{sp.GetPath()}.{A_REST_R}"))
        s = self.array(vals[2], np.float32, f"{sp.GetPath()}.{A_REST_S}")
        if t.shape != (b, 3) or q.shape != (b, 4) or s.shape != (b, 3):
            self.warn(
                f"{sp.GetPath()}: exact rest copies have the wrong shape; using restTransforms"
            )
            return None, None, None
        m = compose_trs(t, q, s)
        tol = 1e-6 * max(1.0, float(np.abs(rest_native).max()))
        err = float(np.abs(m - rest_native).max())
        if err > tol:
            self.warn(
                f"{sp.GetPath()}: restTransforms differ from the exact rest copies by {err:.3g} "
                "(edited outside RigPAPR?); using restTransforms"
            )
            return None, None, None
        return t, q, s

    def bake_root(self, skel_xf, t, q, s, where):
        """Premultiply the root joint's local transform by the Skeleton prim's world transform."""
        m = skel_xf @ compose_trs(t[:1], q[:1], s[:1])
        try:
            t0, q0, s0 = decompose_trs(m)
        except ValueError as exc:
            self.fail(
                f"cannot bake the Skeleton prim's transform into the root joint: {exc}", where
            )
        t, q, s = t.copy(), q.copy(), s.copy()
        t[0], q[0], s[0] = t0[0], q0[0], s0[0]
        return t, q, s

    # ---------------------------------------------------------------- points and skin
    def read_points(self, prim, sq, skeleton: Skeleton, tokens, skel_xf):
        from pxr import Usd, UsdGeom

        where = str(prim.GetPath())
        gb = UsdGeom.PointBased(prim)
        pv = gb.GetPointsAttr().Get(Usd.TimeCode.EarliestTime()) if gb else None
        if pv is None:
            self.fail("the skinned prim has no points", f"{where}.points")
        pos = self.array(pv, np.float32, f"{where}.points")
        if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) == 0:
            self.fail(
                f"points must be a non-empty float3[] array, got shape {list(pos.shape)}",
                f"{where}.points",
            )
        if not np.all(np.isfinite(pos)):
            bad = int(np.argwhere(~np.isfinite(pos))[0][0])
            self.fail(f"point {bad} is not finite ({pos[bad].tolist()})", f"{where}.points")
        n = len(pos)

        # influences
        ji, jw = sq.GetJointIndicesPrimvar(), sq.GetJointWeightsPrimvar()
        if not ji or not jw or not ji.HasAuthoredValue() or not jw.HasAuthoredValue():
            self.fail("skel:jointIndices / skel:jointWeights primvars are missing", where)
        ki, kw = ji.GetElementSize(), jw.GetElementSize()
        if ki != kw:
            self.fail(
                f"primvars:skel:jointIndices has elementSize {ki} but primvars:skel:jointWeights has {kw}; "
                "they must agree (K influences per point)",
                f"{where}.primvars:skel:jointIndices",
            )
        k = int(ki)
        idx = self.array(ji.Get(), np.int32, f"{where}.primvars:skel:jointIndices")
        w = self.array(jw.Get(), np.float32, f"{where}.primvars:skel:jointWeights")
        if len(idx) != len(w):
            self.fail(
                f"jointIndices has {len(idx)} values, jointWeights {len(w)}",
                f"{where}.primvars:skel:jointWeights",
            )
        if sq.IsRigidlyDeformed():
            if len(idx) != k:
                self.fail(
                    f"constant influences need {k} values, found {len(idx)}",
                    f"{where}.primvars:skel:jointIndices",
                )
            idx, w = np.tile(idx, n), np.tile(w, n)
        if len(idx) != n * k:
            self.fail(
                f"jointIndices/jointWeights hold {len(idx)} values; expected N*K = {n}*{k} = {n * k} "
                "(vertex interpolation, elementSize K)",
                f"{where}.primvars:skel:jointIndices",
            )
        idx, w = idx.reshape(n, k), w.reshape(n, k)
        local_order = sq.GetJointOrder()
        b = skeleton.num_joints
        if local_order:
            tok_index = {t: i for i, t in enumerate(tokens)}
            lo = [str(t) for t in local_order]
            missing = [t for t in lo if t not in tok_index]
            if missing:
                self.fail(
                    f"skel:joints names joints not in the skeleton: {missing[:3]}",
                    f"{where}.skel:joints",
                )
            remap = np.array([tok_index[t] for t in lo], np.int32)
            if idx.size and (idx.min() < 0 or idx.max() >= len(remap)):
                self.fail(
                    f"joint index out of range 0..{len(remap) - 1} of skel:joints",
                    f"{where}.primvars:skel:jointIndices",
                )
            idx = remap[idx]
        lo_i, hi_i = (int(idx.min()), int(idx.max())) if idx.size else (0, 0)
        if lo_i < 0 or hi_i >= b:
            self.fail(
                f"joint index {hi_i if hi_i >= b else lo_i} out of range 0..{b - 1}",
                f"{where}.primvars:skel:jointIndices",
            )
        try:
            if self.ours:
                skin = Skin(idx, w)
            else:
                skin = Skin.from_topk(idx, w.astype(np.float64))
                dev = np.abs(np.sort(w, 1)[:, ::-1] - skin.joint_weights).max()
                if dev > WEIGHT_SUM_TOL:
                    self.warn(
                        f"{where}: joint weights were not sorted/normalized; renormalized (max change {dev:.3g})"
                    )
        except AssetError as exc:
            self.fail(str(exc), f"{where}.primvars:skel:jointWeights")

        # geomBindTransform and the Skeleton prim's transform move the canonical points
        g = np.asarray(sq.GetGeomBindTransform(), dtype=np.float64).T
        m = skel_xf @ g
        if not np.array_equal(m, _EYE4):
            if self.ours:
                self.warn(
                    f"{where}: non-identity geomBindTransform or Skeleton transform baked into the points"
                )
            pos = (pos.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)

        # features, influence, colours, radius
        pva = UsdGeom.PrimvarsAPI(prim)
        feats = np.zeros((n, 0), np.float32)
        fp = pva.GetPrimvar(PV_FEATURES)
        if fp and fp.HasAuthoredValue():
            d = int(fp.GetElementSize())
            f = self.array(fp.Get(), np.float32, f"{where}.primvars:{PV_FEATURES}")
            if f.size != n * d:
                self.fail(
                    f"features hold {f.size} floats with elementSize {d}; expected N*D = {n}*{d} = {n * d}",
                    f"{where}.primvars:{PV_FEATURES}",
                )
            declared = self.get(prim, A_FEATURE_DIM)
            if declared is not None and int(declared) != d:
                self.fail(
                    f"feature elementSize {d} disagrees with {NS}:featureDim = {declared}",
                    f"{where}.primvars:{PV_FEATURES}",
                )
            feats = f.reshape(n, d)
        elif self.ours and int(self.get(prim, A_FEATURE_DIM, 0)) != 0:
            self.fail(
                f"{NS}:featureDim says {self.get(prim, A_FEATURE_DIM)} but the features primvar is missing",
                f"{where}.primvars:{PV_FEATURES}",
            )
        ip = pva.GetPrimvar(PV_INFLUENCE)
        if ip and ip.HasAuthoredValue():
            infl = self.array(ip.Get(), np.float32, f"{where}.primvars:{PV_INFLUENCE}")
            if infl.shape != (n,):
                self.fail(
                    f"influence must hold one float per point ({n}), found shape {list(infl.shape)}",
                    f"{where}.primvars:{PV_INFLUENCE}",
                )
        else:
            if self.ours:
                self.fail("the influence primvar is missing", f"{where}.primvars:{PV_INFLUENCE}")
            infl = np.zeros(n, np.float32)
        colors = None
        cp = pva.GetPrimvar("displayColor")
        if cp and cp.HasAuthoredValue():
            c = self.array(cp.Get(), np.float32, f"{where}.primvars:displayColor")
            if c.shape == (n, 3):
                colors = c
            elif c.shape == (1, 3) and cp.GetInterpolation() == "constant":
                colors = np.repeat(c, n, 0)
            else:
                self.warn(
                    f"{where}.primvars:displayColor of shape {list(c.shape)} ignored (not one per point)"
                )
            if colors is not None and (colors.min() < 0 or colors.max() > 1):
                self.warn(f"{where}.primvars:displayColor outside [0, 1]; clipped")
                colors = np.clip(colors, 0, 1)
        radius = 0.0
        widths = None
        if prim.IsA(UsdGeom.Points):
            wv = UsdGeom.Points(prim).GetWidthsAttr().Get()
            if wv is not None and len(wv):
                widths = np.asarray(wv, dtype=np.float64)
        exact_r = self.get(prim, A_RADIUS)
        if exact_r is not None and (
            widths is None or abs(widths.mean() / 2 - exact_r) <= 1e-6 * max(abs(exact_r), 1e-30)
        ):
            radius = float(exact_r)
        elif widths is not None:
            if exact_r is not None:
                self.warn(f"{where}.widths disagree with {A_RADIUS}; using the widths")
            radius = float(widths.mean() / 2)
        try:
            pc = PointCloud(pos, feats, infl, colors, radius)
        except AssetError as exc:
            self.fail(str(exc).removeprefix(f"{exc.field}: "), exc.field)
        return pc, skin

    # ---------------------------------------------------------------- animations
    def read_animations(self, skel, skq, skeleton: Skeleton, tokens, skel_xf):
        from pxr import Usd, UsdSkel

        bound = skq.GetAnimQuery()
        bound_path = bound.GetPrim().GetPath() if bound else None
        prims = [p for p in Usd.PrimRange(self.root) if p.IsA(UsdSkel.Animation)]
        if bound_path is not None and not any(p.GetPath() == bound_path for p in prims):
            prims.insert(0, bound.GetPrim())  # bound from outside the SkelRoot

        def key(p):
            ci = self.get(p, A_CLIP_INDEX)
            return (
                0 if p.GetPath() == bound_path else 1,
                ci if ci is not None else 10**9,
                str(p.GetPath()),
            )

        prims.sort(key=key)
        anims, paths, times = [], [], []
        for p in prims:
            a, tc = self.read_animation(p, skeleton, tokens, skel_xf)
            if a is None:
                continue
            if any(x.name == a.name for x in anims):
                a.name = f"{a.name}_{len(anims)}"
                self.warn(f"{p.GetPath()}: duplicate clip name; renamed to {a.name!r}")
            anims.append(a)
            paths.append(str(p.GetPath()))
            times.append(tc)
        return anims, paths, times

    def read_animation(self, prim, skeleton: Skeleton, tokens, skel_xf):
        from pxr import Usd, UsdSkel

        where = str(prim.GetPath())
        an = UsdSkel.Animation(prim)
        b = skeleton.num_joints
        atoks = [str(t) for t in (an.GetJointsAttr().Get() or [])]
        if self.ours and atoks != list(tokens):
            self.fail(
                f"the animation animates {len(atoks)} joints {atoks[:3]}...; the skeleton has {b} "
                f"({list(tokens)[:3]}...): they must be the same joints in the same order",
                f"{where}.joints",
            )
        tok_index = {t: i for i, t in enumerate(tokens)}
        unknown = [t for t in atoks if t not in tok_index]
        if unknown:
            self.fail(
                f"the animation names joints that are not in the skeleton: {unknown[:3]}",
                f"{where}.joints",
            )
        if not atoks:
            self.warn(f"{where}: animates no joints; skipped")
            return None, None
        if len(set(atoks)) != len(atoks):
            self.fail("the animation lists a joint twice", f"{where}.joints")
        cols = np.array([tok_index[t] for t in atoks])
        if len(atoks) < b:
            self.warn(
                f"{where}: animates {len(atoks)} of {b} joints; the others keep their rest transform"
            )
        attrs = {
            "translations": an.GetTranslationsAttr(),
            "rotations": an.GetRotationsAttr(),
            "scales": an.GetScalesAttr(),
        }
        samples = {}
        for nm, a in attrs.items():
            if not a or not a.HasAuthoredValue():
                if self.ours:
                    self.fail(
                        f"{nm} is not authored; UsdSkel would silently use the rest pose",
                        f"{where}.{nm}",
                    )
                samples[nm] = None
            else:
                samples[nm] = list(a.GetTimeSamples())
        authored = [s for s in samples.values() if s is not None]
        if not authored:
            self.warn(f"{where}: no translations, rotations or scales authored; skipped")
            return None, None
        all_times = sorted(set().union(*[set(s) for s in authored]))
        nf = self.get(prim, A_NUM_FRAMES) if self.ours else None
        if nf is not None and (isinstance(nf, bool) or not isinstance(nf, (int, np.integer))):
            self.fail(f"numFrames {nf!r} must be an integer", f"{where}.{A_NUM_FRAMES}")
        one_pose = (
            nf is not None and int(nf) == 1 and not all_times
        )  # a one-frame clip: default values
        if self.ours and not one_pose:
            if nf is not None and int(nf) != len(all_times):
                # checked before anything is sized by it: every frame 0..numFrames-1 must be a time sample
                self.fail(
                    f"numFrames {nf!r} must be an integer equal to the {len(all_times)} authored time samples",
                    f"{where}.{A_NUM_FRAMES}",
                )
            expect = list(range(len(all_times)))
            for nm, s in samples.items():
                if [float(x) for x in s] != [float(x) for x in expect]:
                    missing = sorted(set(expect) - set(s))
                    self.fail(
                        f"{nm} must be authored at every frame 0..{len(expect) - 1}; "
                        f"{'missing frames ' + str(missing[:5]) if missing else 'unexpected time samples'}",
                        f"{where}.{nm}",
                    )
            all_times = [float(x) for x in expect]
        if not all_times:
            all_times = [Usd.TimeCode.Default()]
            tcs = np.zeros(1)
        else:
            tcs = np.asarray(all_times, dtype=np.float64)
        t_n = len(all_times)
        rt = np.broadcast_to(skeleton.rest_translations, (t_n, b, 3)).copy()
        rr = np.broadcast_to(skeleton.rest_rotations, (t_n, b, 4)).copy()
        rs = np.broadcast_to(skeleton.rest_scales, (t_n, b, 3)).copy()
        exact_attr = prim.GetAttribute(A_SCALES) if self.ours else None
        use_exact = bool(exact_attr) and exact_attr.HasAuthoredValue()
        scale_err = 0.0
        for f, tm in enumerate(all_times):
            tc = tm if not isinstance(tm, float) else Usd.TimeCode(tm)
            vals = {}
            for nm, a in attrs.items():
                if samples[nm] is None:
                    continue
                v = a.Get(tc)
                if v is None:
                    self.fail(f"no {nm} value at time {tm}", f"{where}.{nm}")
                arr = self.array(v, np.float32, f"{where}.{nm}")
                width = 4 if nm == "rotations" else 3
                if arr.shape != (len(atoks), width):
                    self.fail(
                        f"{nm} at time {tm} has shape {list(arr.shape)}; expected [{len(atoks)}, {width}] "
                        f"(one per animated joint)",
                        f"{where}.{nm}",
                    )
                vals[nm] = arr
            if "translations" in vals:
                rt[f, cols] = vals["translations"]
            if "rotations" in vals:
                rr[f, cols] = quatf_layout_to_wxyz(vals["rotations"])
            if "scales" in vals:
                s_native = vals["scales"]
                if use_exact:
                    ev = exact_attr.Get(tc)
                    ex = (
                        self.array(ev, np.float32, f"{where}.{A_SCALES}")
                        if ev is not None
                        else None
                    )
                    if ex is None or ex.shape != s_native.shape:
                        use_exact = False
                    else:
                        err = np.abs(ex.astype(np.float64) - s_native) - (1e-3 * np.abs(ex) + 1e-7)
                        scale_err = max(scale_err, float(err.max()))
                        if scale_err > 0:
                            use_exact = False
                        else:
                            s_native = ex
                rs[f, cols] = s_native
        if self.ours and exact_attr and exact_attr.HasAuthoredValue() and not use_exact:
            # the exact copies disagree with the native half scales somewhere: trust native everywhere
            self.warn(
                f"{where}: scales differ from the exact {A_SCALES} copies (edited outside RigPAPR?); "
                "using the native half-precision scales"
            )
            for f, tm in enumerate(all_times):
                rs[f, cols] = self.array(
                    attrs["scales"].Get(Usd.TimeCode(tm)), np.float32, f"{where}.scales"
                )
        norms = np.linalg.norm(rr.astype(np.float64), axis=-1)
        if np.any(np.abs(norms - 1) > 1e-3):
            if self.ours:
                self.fail("rotations are not unit quaternions", f"{where}.rotations")
            self.warn(f"{where}: rotations were not unit quaternions; normalized")
            rr = (rr / norms[..., None]).astype(np.float32)
        if not np.array_equal(skel_xf, _EYE4):
            for f in range(t_n):
                rt[f], rr[f], rs[f] = self.bake_root(
                    skel_xf, rt[f], rr[f], rs[f], f"{where} frame {f}"
                )
        name = self.get(prim, A_CLIP_NAME, prim.GetName())
        fps = self.get(prim, A_FPS)
        if fps is None:
            fps = self.stage.GetTimeCodesPerSecond()
        bf = self.get(prim, A_BINDING_FRAME)
        bf = None if bf is None or int(bf) < 0 else int(bf)
        try:
            anim = Animation(str(name), float(fps), rr, rt, rs, bf)
        except AssetError as exc:
            self.fail(str(exc).removeprefix(f"{exc.field}: "), exc.field)
        return anim, tcs

    # ---------------------------------------------------------------- cameras, renderer, provenance
    def read_cameras(self, stage) -> list:
        from pxr import Usd, UsdGeom

        found = []
        for p in stage.Traverse():
            if not p.IsA(UsdGeom.Camera):
                continue
            where = str(p.GetPath())
            cam = UsdGeom.Camera(p)
            if cam.GetProjectionAttr().Get() not in (None, "perspective"):
                self.warn(f"{where}: orthographic camera skipped")
                continue
            m = np.asarray(
                cam.ComputeLocalToWorldTransform(Usd.TimeCode.EarliestTime()), dtype=np.float64
            ).T
            lens = {
                k: float(self.get(p, k, d))
                for k, d in (
                    ("focalLength", 50.0),
                    ("horizontalAperture", 20.955),
                    ("verticalAperture", 15.2908),
                    ("horizontalApertureOffset", 0.0),
                    ("verticalApertureOffset", 0.0),
                )
            }
            width, height = self.get(p, A_CAM["width"]), self.get(p, A_CAM["height"])
            if width is None or height is None:
                width = 1024
                height = max(
                    1, int(round(width * lens["verticalAperture"] / lens["horizontalAperture"]))
                )
                self.warn(f"{where}: no image size recorded; assuming {width}x{height}")
            width, height = int(width), int(height)
            try:
                fx, fy, cx, cy = intrinsics_from_lens(lens, width, height)
            except ZeroDivisionError:
                self.fail("zero aperture", where)
            clip = cam.GetClippingRangeAttr().Get()
            near, far = (float(clip[0]), float(clip[1])) if clip is not None else (1e-3, 1e6)
            exact = {k: self.get(p, A_CAM[k]) for k in ("fx", "fy", "cx", "cy", "near", "far")}
            native = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "near": near, "far": far}
            vals = dict(native)
            if all(v is not None for v in exact.values()):
                # the written clippingRange is narrowed to the subject (usd.write.clipping_range): not compared
                bad = [
                    k
                    for k in ("fx", "fy", "cx", "cy")
                    if abs(exact[k] - native[k]) > 1e-5 * max(1.0, abs(exact[k]))
                ]
                if bad:
                    self.warn(
                        f"{where}: lens attributes disagree with the exact {NS}: copies ({bad}); using the lens"
                    )
                else:
                    vals = {k: float(v) for k, v in exact.items()}
            name = str(self.get(p, A_CAM["name"], p.GetName()))
            try:
                c = Camera(
                    m,
                    vals["fx"],
                    vals["fy"],
                    vals["cx"],
                    vals["cy"],
                    width,
                    height,
                    name,
                    vals["near"],
                    vals["far"],
                )
            except AssetError as exc:
                self.fail(str(exc), where)
            found.append((self.get(p, A_CAM["index"], 10**9), len(found), c))
        found.sort(key=lambda x: x[:2])
        return [c for _, _, c in found]

    def read_renderer(self, root):
        from pxr import Usd

        prim = next((p for p in Usd.PrimRange(root) if p.GetAttribute(A_R_SETTINGS)), None)
        if prim is None:
            return None
        where = str(prim.GetPath())
        try:
            settings = json.loads(self.get(prim, A_R_SETTINGS, "{}"))
        except json.JSONDecodeError as exc:
            self.fail(f"renderer settings are not valid JSON: {exc}", f"{where}.{A_R_SETTINGS}")
        names = [str(x) for x in self.get(prim, A_R_NAMES, [])]
        dtypes = [str(x) for x in self.get(prim, A_R_DTYPES, [])]
        if len(names) != len(dtypes):
            self.fail(
                f"{len(names)} weight names but {len(dtypes)} dtypes", f"{where}.{A_R_DTYPES}"
            )
        weights = {}
        for i, (nm, dt) in enumerate(zip(names, dtypes)):
            attr = A_R_WEIGHT.format(i)
            v, shape = self.get(prim, attr), self.get(prim, attr + ":shape")
            if v is None or shape is None:
                self.fail(
                    f"renderer weight {nm!r} is missing its values or shape", f"{where}.{attr}"
                )
            if dt not in WEIGHT_TYPES:
                self.fail(
                    f"unknown dtype {dt!r} for renderer weight {nm!r}", f"{where}.{A_R_DTYPES}"
                )
            a = self.array(v, np.dtype(dt), f"{where}.{attr}")
            try:
                shape = tuple(int(x) for x in shape)
            except (TypeError, ValueError, OverflowError):
                self.fail(
                    f"renderer weight {nm!r} has a shape that is not a list of integers",
                    f"{where}.{attr}:shape",
                )
            if any(x < 0 for x in shape):
                self.fail(
                    f"renderer weight {nm!r} has a negative dimension in its shape {list(shape)}",
                    f"{where}.{attr}:shape",
                )
            count = 1
            for x in shape:  # Python integers: no int64 overflow
                count *= x
            if count != a.size:
                self.fail(
                    f"renderer weight {nm!r} holds {a.size} values for shape {list(shape)}",
                    f"{where}.{attr}",
                )
            weights[nm] = a.reshape(shape)
        try:
            return RendererState(settings, weights)
        except AssetError as exc:
            self.fail(str(exc).removeprefix(f"{exc.field}: "), exc.field)

    def read_provenance(self, root) -> Provenance:
        s = self.get(root, A_PROVENANCE)
        if s is None:
            return Provenance(
                tool="unknown",
                version="",
                created=Provenance.file_time(self.path),
                notes={"imported_from": str(self.path)},
            )
        try:
            d = json.loads(s)
            if not isinstance(d, dict):
                raise ValueError("not a JSON object")
            return Provenance.from_dict(d)
        except (ValueError, TypeError) as exc:
            self.fail(
                f"provenance is not a valid JSON object: {exc}", f"{root.GetPath()}.{A_PROVENANCE}"
            )


def _check_zip(path: Path) -> None:
    """A .usdz must be a complete zip whose first entry is a USD layer (USD's own zip reader accepts a
    package whose central directory was cut off)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise FormatError(path, f"not a complete usdz (zip) package: {exc}") from None
    if not names or Path(names[0]).suffix.lower() not in (".usdc", ".usda", ".usd"):
        raise FormatError(
            path, f"the first file of a usdz package must be a USD layer, found {names[:1]}"
        )


def read(path) -> UsdReadResult:
    """Read a USD file into a RiggedPointAsset with the reader's warnings (see ``load``)."""
    from pxr import Tf

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "file does not exist")
    if path.suffix.lower() == ".usdz":
        _check_zip(path)
    require_pxr()
    reader = _Reader(path)
    error = None
    with Tf.DiagnosticTrap() as trap:  # USD's warnings go into the result instead of stderr
        try:
            with tf_errors_as_format_errors(path, "read the file"):
                res = reader.read()
        except (FormatError, AssetError) as exc:
            error = exc  # raised after the trap closed: a trap left by an exception re-posts its warnings
        tf_warnings = [" ".join(str(w.commentary).split()) for w in trap.GetWarnings()]
        trap.Clear()  # discard: they are in the result (Dismiss would re-post them)
    if error is not None:
        error.usd_warnings = tf_warnings  # for validate(): what USD said while the read failed
        raise error
    res.warnings.extend(f"USD: {w}" for w in tf_warnings)
    return res


def load(path) -> RiggedPointAsset:
    """Read a RiggedPointAsset from a USD file; warnings of the reader are issued with ``warnings.warn``.

    Our own files round-trip bit-exactly; foreign UsdSkel files load their skinned Points or Mesh
    prim (features empty, influence zeros, no renderer). Bad files raise FormatError naming the file."""
    import warnings

    res = read(path)
    for w in res.warnings:
        warnings.warn(f"{path}: {w}", stacklevel=2)
    return res.asset
