"""Top-K point selection per ray: the plain-torch oracle and the accelerated version.

Definition (both implementations): for a ray with origin o and unit direction d, a point p
is *eligible* when it lies in front of the origin along the ray, ``s = (p - o).d > 0``, and
its perpendicular distance to the ray line, ``|t| = |(p - o) - s d|``, is at most
``max_distance`` (None = no cut-off). The selection is the K eligible points with the
smallest ``|t|`` (ties broken by the smaller point index), sorted by increasing ``|t|``;
slots beyond the number of eligible points hold index -1 and distance +inf.

Selection is non-differentiable (it returns indices); the renderer recomputes the
geometry of the selected points with autograd.

``select_topk`` dispatches: on CPU tensors it runs compiled numba kernels (screen-space
binning with a conservative footprint, so it is exact); on any other device it runs the
chunked torch brute force (no numba-cuda dependency).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from ..errors import InputError


class Selection(NamedTuple):
    """indices [R, K] int64 (-1 = empty slot), distances [R, K] perpendicular |t| (+inf when empty)."""

    indices: torch.Tensor
    distances: torch.Tensor


def _check_inputs(points, origins, dirs, k, max_distance):
    for name, x in (("points", points), ("origins", origins), ("dirs", dirs)):
        if not isinstance(x, torch.Tensor):
            raise InputError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
        if x.ndim != 2 or x.shape[1] != 3:
            raise InputError(
                f"{name}: expected shape [{'N' if name == 'points' else 'R'}, 3], got {list(x.shape)}"
            )
        if not x.is_floating_point():
            raise InputError(f"{name}: expected a floating-point tensor, got {x.dtype}")
    if origins.shape[0] != dirs.shape[0]:
        raise InputError(
            f"origins/dirs: expected the same number of rays, got {origins.shape[0]} and {dirs.shape[0]}"
        )
    if not (points.device == origins.device == dirs.device):
        raise InputError(
            f"points/origins/dirs: expected one device, got {points.device}, {origins.device}, {dirs.device}"
        )
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise InputError(f"k: expected an integer >= 1, got {k!r}")
    if max_distance is not None and not (math.isfinite(max_distance) and max_distance > 0):
        raise InputError(
            f"max_distance: expected None or a finite number > 0, got {max_distance!r}"
        )


def _unit(d: torch.Tensor) -> torch.Tensor:
    n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    if bool((n == 0).any()):
        raise InputError("dirs: every ray direction must be non-zero")
    return d / n


@torch.no_grad()
def select_topk_bruteforce(
    points: torch.Tensor,  # [N, 3]
    origins: torch.Tensor,  # [R, 3]
    dirs: torch.Tensor,  # [R, 3], normalised here
    k: int,
    max_distance: float | None = None,
    chunk_elems: int = 1 << 18,
    compute_dtype: torch.dtype | None = None,
) -> Selection:
    """The oracle: every point against every ray, on the inputs' device, ``chunk_elems``
    (rays x points) at a time to bound memory. Computed in ``compute_dtype`` (default float64,
    the inputs' dtype on devices without float64 such as MPS), the precision of the numba path."""
    _check_inputs(points, origins, dirs, k, max_distance)
    out_dtype = points.dtype
    if compute_dtype is None:
        compute_dtype = points.dtype if points.device.type == "mps" else torch.float64
    points, origins, dirs = (x.detach().to(compute_dtype) for x in (points, origins, dirs))
    d = _unit(dirs)
    R, N = d.shape[0], points.shape[0]
    r2 = math.inf if max_distance is None else float(max_distance) ** 2
    idx_out = torch.full((R, k), -1, dtype=torch.int64, device=points.device)
    dist_out = torch.full((R, k), math.inf, dtype=out_dtype, device=points.device)
    kk = min(k, N)
    if N == 0 or R == 0:
        return Selection(idx_out, dist_out)
    step = max(1, chunk_elems // max(N, 1))
    for a in range(0, R, step):
        b = min(R, a + step)
        v = points[None, :, :] - origins[a:b, None, :]  # [C, N, 3]
        s = (v * d[a:b, None, :]).sum(-1)  # [C, N]
        t = v - s[..., None] * d[a:b, None, :]
        d2 = (t * t).sum(-1)
        d2 = torch.where((s > 0) & (d2 <= r2), d2, torch.full_like(d2, math.inf))
        vals, ind = torch.topk(d2, kk, dim=-1, largest=False, sorted=True)
        empty = torch.isinf(vals)
        idx_out[a:b, :kk] = torch.where(empty, torch.full_like(ind, -1), ind)
        dist_out[a:b, :kk] = vals.sqrt().to(out_dtype)
    return Selection(idx_out, dist_out)


def _frame(axis: np.ndarray) -> np.ndarray:
    """Rotation whose rows are (e1, e2, axis), right-handed."""
    a = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.stack([e1, e2, a])


class SelectStats(NamedTuple):
    groups: int
    faces: int
    pairs: int
    exhaustive_rays: int


_last_stats: SelectStats | None = None


def _select_face(kern, P, o, D, rays, k, r, out_idx, out_d2, axis, cell_rays: float):
    """Binned exact selection for rays (indices) from origin o all within < 90 deg of axis."""
    Rm = _frame(axis)
    Dl = D[rays] @ Rm.T
    cosmin = float(Dl[:, 2].min())
    phi_max = math.acos(max(-1.0, min(1.0, cosmin)))
    rgx, rgy = Dl[:, 0] / Dl[:, 2], Dl[:, 1] / Dl[:, 2]
    gx, gy, rho, flag = kern.point_footprints(P, o, Rm, r, phi_max)
    x0, x1, y0, y1 = float(rgx.min()), float(rgx.max()), float(rgy.min()), float(rgy.max())
    area = max((x1 - x0) * (y1 - y0), 1e-300)
    spacing = math.sqrt(area / len(rays))  # mean distance between neighbouring rays
    binned = rho[flag == 1]
    rho_med = float(np.median(binned)) if binned.size else spacing
    # cells of ~cell_rays x cell_rays rays, but not much smaller than a footprint
    h = max(spacing * cell_rays, rho_med, (x1 - x0) / 2048, (y1 - y0) / 2048, 1e-12)
    nx = int(math.floor((x1 - x0) / h)) + 1
    ny = int(math.floor((y1 - y0) / h)) + 1
    rcell = kern.ray_cells(rgx, rgy, x0, y0, h, nx, ny)
    occupied = np.zeros(nx * ny, dtype=np.bool_)
    occupied[rcell] = True
    start, items, glob = kern.bin_points(gx, gy, rho, flag, x0, y0, h, nx, ny, occupied)
    kern.select_binned(P, o, D, rays, rcell, start, items, glob, k, r * r, out_idx, out_d2)
    return int(items.shape[0])


def _faces(D: np.ndarray, rays: np.ndarray):
    """Split one origin's rays into groups each within 60 deg (one group) or 54.7 deg (cube faces)
    of an axis."""
    m = D[rays].mean(0)
    nm = np.linalg.norm(m)
    if nm > 1e-6:
        axis = m / nm
        if float((D[rays] @ axis).min()) >= math.cos(math.radians(60.0)):
            return [(axis, rays)]
    out = []
    Dr = D[rays]
    dom = np.abs(Dr).argmax(1)
    sign = np.sign(Dr[np.arange(len(rays)), dom])
    for ax in range(3):
        for sg in (-1.0, 1.0):
            sel = rays[(dom == ax) & (sign == sg)]
            if sel.size:
                axis = np.zeros(3)
                axis[ax] = sg
                out.append((axis, sel))
    return out


def select_topk_numba(
    points: torch.Tensor,  # [N, 3]
    origins: torch.Tensor,  # [R, 3]
    dirs: torch.Tensor,  # [R, 3]
    k: int,
    max_distance: float | None = None,
    cell_rays: float = 4.0,
    max_groups: int = 16,
) -> Selection:
    """Exact accelerated selection (CPU, float64, numba, parallel over rays).

    Rays are grouped by origin (more than ``max_groups`` distinct origins: compiled brute force)
    and, per origin, by direction into groups within < 90 deg of an axis. Per group, points are
    binned into a uniform grid over the gnomonic (pinhole) plane of that axis by a conservative
    bound of the disc their eligibility cone projects to, and each ray tests only the points of
    its cell. Without a cut-off, the search runs with growing radii; a ray is settled as soon as
    K points lie within the radius, and the remaining ones go to the compiled brute force.
    """
    global _last_stats
    _check_inputs(points, origins, dirs, k, max_distance)
    from . import _select_numba as kern

    dev, dtype = points.device, points.dtype
    P = np.ascontiguousarray(points.detach().to("cpu", torch.float64).numpy())
    O = np.ascontiguousarray(origins.detach().to("cpu", torch.float64).numpy())
    D = np.ascontiguousarray(_unit(dirs.detach().to("cpu", torch.float64)).numpy())
    R, N = D.shape[0], P.shape[0]
    out_idx = np.full((R, k), -1, dtype=np.int64)
    out_d2 = np.full((R, k), np.inf)
    pairs = faces_n = 0
    exhaustive = np.zeros(0, dtype=np.int64)
    if R and N:
        if bool((O == O[0]).all()):
            groups = [(O[0], np.arange(R, dtype=np.int64))]
        else:
            uniq, inv = np.unique(O, axis=0, return_inverse=True)
            inv = inv.reshape(-1)
            groups = (
                []
                if len(uniq) > max_groups
                else [(uniq[g], np.nonzero(inv == g)[0].astype(np.int64)) for g in range(len(uniq))]
            )
            if not groups:
                exhaustive = np.arange(R, dtype=np.int64)
        if max_distance is not None:
            radii = [float(max_distance)]
        else:
            ext = float(np.linalg.norm(P.max(0) - P.min(0))) or 1.0
            radii = [ext * 0.01 * 4**i for i in range(3)]
        rest_all = [exhaustive]
        for o, rays in groups:
            o = np.ascontiguousarray(o)
            todo = rays
            for r in radii:
                for axis, sel in _faces(D, todo):
                    pairs += _select_face(
                        kern, P, o, D, sel, k, r, out_idx, out_d2, axis, cell_rays
                    )
                    faces_n += 1
                if max_distance is not None:
                    break
                todo = todo[out_idx[todo, k - 1] < 0]  # fewer than K within r: not settled
                if todo.size == 0:
                    break
            if max_distance is None and todo.size:
                rest_all.append(todo)
        rest = np.concatenate(rest_all)
        if rest.size:
            r2 = math.inf if max_distance is None else float(max_distance) ** 2
            kern.select_exhaustive(P, O, D, rest, k, r2, out_idx, out_d2)
        exhaustive = rest
        _last_stats = SelectStats(len(groups), faces_n, pairs, int(exhaustive.size))
    idx = torch.from_numpy(out_idx).to(dev)
    dist = torch.from_numpy(np.sqrt(out_d2)).to(device=dev, dtype=dtype)
    return Selection(idx, dist)


def select_topk(
    points: torch.Tensor,  # [N, 3]
    origins: torch.Tensor,  # [R, 3]
    dirs: torch.Tensor,  # [R, 3]
    k: int,
    max_distance: float | None = None,
    method: str = "auto",
) -> Selection:
    """Top-K selection; ``method`` = ``"auto"`` (numba on CPU tensors, torch brute force elsewhere),
    ``"numba"`` or ``"bruteforce"``. Same result up to exact distance ties."""
    if method == "auto":
        method = "numba" if points.device.type == "cpu" else "bruteforce"
    if method == "numba":
        return select_topk_numba(points, origins, dirs, k, max_distance)
    if method == "bruteforce":
        return select_topk_bruteforce(points, origins, dirs, k, max_distance)
    raise InputError(f"method: expected 'auto', 'numba' or 'bruteforce', got {method!r}")
