"""Compiled (numba) kernels of the top-K selection. Float64 throughout.

Imported lazily by ``select.py``; every kernel has the plain-torch twin
``select_topk_bruteforce`` as its oracle. All kernels keep, per ray, the K eligible
points smallest in ``(perpendicular distance^2, point index)`` (lexicographic, so the
result does not depend on the order candidates are visited), sorted ascending.

Eligibility of point p for ray (o, d), |d| = 1: ``s = (p - o).d > 0`` and
``|(p - o) - s d|^2 <= r2``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# A point whose eligibility cone reaches this far from the group's axis is tested against
# every ray of the group instead of being binned (its gnomonic footprint would be huge).
_THETA_CAP = math.radians(80.0)


@nb.njit(cache=True, inline="always")
def _insert(out_idx, out_d2, j, k, i, d2):
    last = k - 1
    if d2 > out_d2[j, last]:
        return
    if d2 == out_d2[j, last] and out_idx[j, last] >= 0 and i > out_idx[j, last]:
        return
    pos = last
    while pos > 0:
        pd = out_d2[j, pos - 1]
        if pd > d2 or (pd == d2 and out_idx[j, pos - 1] > i):
            out_d2[j, pos] = pd
            out_idx[j, pos] = out_idx[j, pos - 1]
            pos -= 1
        else:
            break
    out_d2[j, pos] = d2
    out_idx[j, pos] = i


@nb.njit(cache=True, inline="always")
def _test(P, i, ox, oy, oz, dx, dy, dz, r2):
    vx = P[i, 0] - ox
    vy = P[i, 1] - oy
    vz = P[i, 2] - oz
    s = vx * dx + vy * dy + vz * dz
    if s <= 0.0:
        return -1.0
    tx = vx - s * dx
    ty = vy - s * dy
    tz = vz - s * dz
    d2 = tx * tx + ty * ty + tz * tz
    if d2 > r2:
        return -1.0
    return d2


@nb.njit(parallel=True, cache=True)
def select_exhaustive(P, O, D, rays, k, r2, out_idx, out_d2):
    """Every point against every ray in ``rays`` (indices into O/D/out): the compiled brute force,
    used for ray sets without a shared origin and for the rays a cut-off-free search has not
    settled."""
    n = P.shape[0]
    for jj in nb.prange(rays.shape[0]):
        j = rays[jj]
        for q in range(k):
            out_idx[j, q] = -1
            out_d2[j, q] = np.inf
        ox, oy, oz = O[j, 0], O[j, 1], O[j, 2]
        dx, dy, dz = D[j, 0], D[j, 1], D[j, 2]
        for i in range(n):
            d2 = _test(P, i, ox, oy, oz, dx, dy, dz, r2)
            if d2 >= 0.0:
                _insert(out_idx, out_d2, j, k, i, d2)


@nb.njit(parallel=True, cache=True)
def point_footprints(P, o, Rm, r, phi_max):
    """Conservative gnomonic footprint of each point's eligibility cone.

    Local frame: rows of ``Rm`` are (e1, e2, axis); the group's rays all make an angle
    <= phi_max (< 90 deg) with ``axis``. For a point at distance L > r from the origin, the rays
    that pass within r of it (with s > 0) are exactly those within angle alpha = asin(r / L)
    of its direction w. Every direction within alpha of w has polar angle <= theta + alpha,
    and the gnomonic map g(x) = (x1 / x3, x2 / x3) stretches arcs inside the (convex) cap of
    that radius by at most 1 / cos^2(theta + alpha), so those rays' gnomonic points lie in the
    disc of radius rho = alpha / cos^2(theta + alpha) around g(w).

    Returns (gx, gy, rho, flag) with flag 0 = eligible for no ray of the group,
    1 = binned by its disc, 2 = tested against every ray (L <= r, or theta + alpha >= 80 deg).
    """
    n = P.shape[0]
    gx = np.zeros(n)
    gy = np.zeros(n)
    rho = np.zeros(n)
    flag = np.zeros(n, dtype=np.int8)
    for i in nb.prange(n):
        vx = P[i, 0] - o[0]
        vy = P[i, 1] - o[1]
        vz = P[i, 2] - o[2]
        x = Rm[0, 0] * vx + Rm[0, 1] * vy + Rm[0, 2] * vz
        y = Rm[1, 0] * vx + Rm[1, 1] * vy + Rm[1, 2] * vz
        z = Rm[2, 0] * vx + Rm[2, 1] * vy + Rm[2, 2] * vz
        L = math.sqrt(x * x + y * y + z * z)
        if L <= r * (1.0 + 1e-6) + 1e-300:
            flag[i] = 2
            continue
        alpha = math.asin(min(1.0, r / L)) * (1.0 + 1e-6) + 1e-12
        theta = math.atan2(math.sqrt(x * x + y * y), z)
        if theta - alpha > phi_max + 1e-9:
            flag[i] = 0
            continue
        if theta + alpha >= _THETA_CAP:
            flag[i] = 2
            continue
        c = math.cos(theta + alpha)
        gx[i] = x / z
        gy[i] = y / z
        rho[i] = alpha / (c * c) * (1.0 + 1e-6) + 1e-12
        flag[i] = 1
    return gx, gy, rho, flag


@nb.njit(cache=True)
def _cell(g, g0, h, n):
    c = int(math.floor((g - g0) / h))
    if c < 0:
        return 0
    if c > n - 1:
        return n - 1
    return c


@nb.njit(cache=True)
def ray_cells(rgx, rgy, x0, y0, h, nx, ny):
    out = np.empty(rgx.shape[0], dtype=np.int64)
    for j in range(rgx.shape[0]):
        out[j] = _cell(rgy[j], y0, h, ny) * nx + _cell(rgx[j], x0, h, nx)
    return out


@nb.njit(cache=True, inline="always")
def _footprint_cells(gx, gy, rho, x0, y0, h, nx, ny):
    """Inclusive cell range (cx0, cx1, cy0, cy1) covered by a footprint disc's bounding square,
    clipped to the grid; cx0 > cx1 when it misses the grid."""
    fx0 = math.floor((gx - rho - x0) / h)
    fx1 = math.floor((gx + rho - x0) / h)
    fy0 = math.floor((gy - rho - y0) / h)
    fy1 = math.floor((gy + rho - y0) / h)
    if fx1 < 0 or fy1 < 0 or fx0 > nx - 1 or fy0 > ny - 1:
        return 1, 0, 1, 0
    return max(int(fx0), 0), min(int(fx1), nx - 1), max(int(fy0), 0), min(int(fy1), ny - 1)


@nb.njit(cache=True)
def bin_points(gx, gy, rho, flag, x0, y0, h, nx, ny, occupied):
    """Counting sort of (cell, point) pairs for the occupied cells each binned point's disc
    touches. Returns (cell_start [nx*ny + 1], items, global_items)."""
    n = gx.shape[0]
    ncell = nx * ny
    counts = np.zeros(ncell + 1, dtype=np.int64)
    ng = 0
    for i in range(n):
        f = flag[i]
        if f == 2:
            ng += 1
        elif f == 1:
            cx0, cx1, cy0, cy1 = _footprint_cells(gx[i], gy[i], rho[i], x0, y0, h, nx, ny)
            if cx0 > cx1:
                continue
            for cy in range(cy0, cy1 + 1):
                for cx in range(cx0, cx1 + 1):
                    c = cy * nx + cx
                    if occupied[c]:
                        counts[c + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    items = np.empty(counts[ncell], dtype=np.int64)
    fill = counts[:ncell].copy()
    glob = np.empty(ng, dtype=np.int64)
    g = 0
    for i in range(n):
        f = flag[i]
        if f == 2:
            glob[g] = i
            g += 1
        elif f == 1:
            cx0, cx1, cy0, cy1 = _footprint_cells(gx[i], gy[i], rho[i], x0, y0, h, nx, ny)
            if cx0 > cx1:
                continue
            for cy in range(cy0, cy1 + 1):
                for cx in range(cx0, cx1 + 1):
                    c = cy * nx + cx
                    if occupied[c]:
                        items[fill[c]] = i
                        fill[c] += 1
    return counts, items, glob


@nb.njit(parallel=True, cache=True)
def select_binned(P, o, D, rays, rcell, cell_start, items, glob, k, r2, out_idx, out_d2):
    """Per ray (parallel): test the points binned in its cell plus the global ones."""
    ox, oy, oz = o[0], o[1], o[2]
    for jj in nb.prange(rays.shape[0]):
        j = rays[jj]
        for q in range(k):
            out_idx[j, q] = -1
            out_d2[j, q] = np.inf
        dx, dy, dz = D[j, 0], D[j, 1], D[j, 2]
        c = rcell[jj]
        for t in range(cell_start[c], cell_start[c + 1]):
            i = items[t]
            d2 = _test(P, i, ox, oy, oz, dx, dy, dz, r2)
            if d2 >= 0.0:
                _insert(out_idx, out_d2, j, k, i, d2)
        for t in range(glob.shape[0]):
            i = glob[t]
            d2 = _test(P, i, ox, oy, oz, dx, dy, dz, r2)
            if d2 >= 0.0:
                _insert(out_idx, out_d2, j, k, i, d2)
