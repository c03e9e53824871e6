"""Skinning weights: bone heat (Baran & Popovic 2007) on the points or on the proxy mesh, the
k-NN inverse-distance transfer, and the bone -> joint assignment.

Heat: solve ``(L + M H) W = M H P`` for all bones at once with one sparse LU factorisation,
where ``L`` is the (weak, positive semi-definite) Laplacian of the points or the proxy mesh and
``M`` its lumped mass (robust-laplacian), ``H_jj = c / d_j^2`` with ``d_j`` the distance from
sample j to the nearest *visible* bone (the segment to it stays inside the proxy solid) and
``P_jb`` the indicator of that bone. Leakage control: Laplacian links whose midpoint leaves the
proxy solid are cut, and a sample's weights are restricted to bones within ``blend_hops`` of
its attachment bone in the skeleton tree.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial import cKDTree

from rigpapr_io.errors import InputError

from .proxy import Proxy
from .settings import RigSettings


def bone_segments(positions: np.ndarray, parents: np.ndarray, leaf_tips: bool = True):
    """Skinning segments of a joint tree: (a [S, 3], b [S, 3], owner [S] joint that takes the
    segment's weight, ends [S, 2] endpoint ids for the adjacency).

    Bones first (bone k: parent -> joint k + 1, owned by the parent, the joint it rotates about);
    then, with ``leaf_tips``, one segment per leaf joint continuing its incoming bone by the same
    length, owned by the leaf (the region beyond a leaf joint moves with the leaf, as artists weight
    heads, hands and tail tips)."""
    positions = np.asarray(positions, np.float64)
    parents = np.asarray(parents, np.int64)
    j = len(parents)
    child = np.arange(1, j)
    a, b = positions[parents[1:]], positions[child]
    owner = parents[1:].copy()
    ends = np.stack([parents[1:], child], 1)
    if leaf_tips and j > 1:
        has = np.zeros(j, bool)
        has[parents[1:]] = True
        leaves = np.flatnonzero(~has)
        d = positions[leaves] - positions[parents[leaves]]
        a = np.concatenate([a, positions[leaves]])
        b = np.concatenate([b, positions[leaves] + d])
        owner = np.concatenate([owner, leaves])
        ends = np.concatenate([ends, np.stack([leaves, j + np.arange(len(leaves))], 1)])
    return a, b, owner, ends


def segment_distances(x: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Distances [N, S] from points x [N, 3] to segments (a [S, 3], b [S, 3]) and the
    closest points [N, S, 3]."""
    ab = b - a  # [S, 3]
    den = np.maximum((ab * ab).sum(1), 1e-300)
    t = np.clip(np.einsum("nsk,sk->ns", x[:, None, :] - a[None], ab) / den, 0, 1)
    c = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(x[:, None, :] - c, axis=2), c


def visibility(
    x: np.ndarray, closest: np.ndarray, proxy: Proxy, samples: int, skip: float
) -> np.ndarray:
    """[N, S] bool: the segment from each point x [N, 3] to its closest point on each bone
    closest [N, S, 3] stays inside the proxy solid (grown by one voxel), ignoring the first
    ``skip`` world units next to the point (the points lie on, or just off, the proxy surface)."""
    t = (np.arange(samples) + 1.0) / (samples + 1.0)
    seg = closest - x[:, None, :]  # [N, S, 3]
    length = np.linalg.norm(seg, axis=2)  # [N, S]
    pts = x[:, None, None, :] + t[None, None, :, None] * seg[:, :, None, :]  # [N, S, T, 3]
    ins = proxy.inside(pts, tolerance_voxels=1.0)
    near = (t[None, None, :] * length[..., None]) < skip
    return np.all(ins | near, axis=2)


def attach(
    x: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    proxy: Proxy | None,
    settings: RigSettings,
    chunk: int = 8192,
):
    """The nearest visible bone of each point: (bone [N] int64, distance [N] float64).

    Points that see no bone are attached to the nearest bone (a fallback Pinocchio does not have;
    it keeps every connected part of the Laplacian anchored)."""
    n = len(x)
    bone = np.empty(n, np.int64)
    dist = np.empty(n)
    skip = 0.0 if proxy is None else max(2.0 * proxy.voxel, 2.0 * proxy.spacing)
    for s in range(0, n, chunk):
        xs = x[s : s + chunk]
        d, c = segment_distances(xs, a, b)
        if proxy is not None:
            vis = visibility(xs, c, proxy, settings.visibility_samples, skip)
            dv = np.where(vis, d, np.inf)
            none = ~np.isfinite(dv.min(1))
            dv[none] = d[none]
        else:
            dv = d
        k = np.argmin(dv, axis=1)
        bone[s : s + chunk] = k
        dist[s : s + chunk] = dv[np.arange(len(xs)), k]
    return bone, dist


def bone_hops(ends: np.ndarray) -> np.ndarray:
    """[S, S] number of steps between segments (ends [S, 2] endpoint ids; segments sharing an
    endpoint are 1 apart)."""
    ends = np.asarray(ends, np.int64)
    nb = len(ends)
    at_joint: dict[int, list] = {}
    for k, (u, v) in enumerate(ends):
        for j in (int(u), int(v)):
            at_joint.setdefault(j, []).append(k)
    nbrs = [set() for _ in range(nb)]
    for bl in at_joint.values():
        for i in bl:
            nbrs[i].update(bl)
    hops = np.full((nb, nb), np.iinfo(np.int64).max // 4, np.int64)
    for s in range(nb):
        hops[s, s] = 0
        q = deque([s])
        while q:
            u = q.popleft()
            for v in nbrs[u]:
                if hops[s, v] > hops[s, u] + 1:
                    hops[s, v] = hops[s, u] + 1
                    q.append(v)
    return hops


def cut_outside_links(lap: sp.spmatrix, x: np.ndarray, proxy: Proxy) -> sp.csr_matrix:
    """Remove Laplacian links whose midpoint lies outside the proxy solid (grown by 1.5 voxels),
    keeping rows summing to zero."""
    c = sp.coo_matrix(lap)
    off = c.row != c.col
    r, k, v = c.row[off], c.col[off], c.data[off]
    mid = 0.5 * (x[r] + x[k])
    cut = ~proxy.inside(mid, tolerance_voxels=1.5)
    if not cut.any():
        return sp.csr_matrix(lap)
    n = lap.shape[0]
    removed = sp.coo_matrix((v[cut], (r[cut], k[cut])), shape=(n, n)).tocsr()
    diag_fix = np.asarray(removed.sum(1)).ravel()
    return (sp.csr_matrix(lap) - removed - sp.diags(diag_fix)).tocsr()


def heat_solve(
    lap: sp.spmatrix, mass: np.ndarray, bone: np.ndarray, dist: np.ndarray, nb: int, c: float
) -> np.ndarray:
    """Bone heat [N, nb] for all bones with one factorisation. lap [N, N] weak Laplacian,
    mass [N] lumped mass, bone [N] attachment bone, dist [N] distance to it."""
    n = lap.shape[0]
    scale = np.median(dist[dist > 0]) if np.any(dist > 0) else 1.0
    h = c / np.maximum(dist, 1e-3 * scale) ** 2
    mh = mass * h
    a = (sp.csr_matrix(lap) + sp.diags(mh)).tocsc()
    rhs = np.zeros((n, nb))
    rhs[np.arange(n), bone] = mh
    try:
        lu = sla.splu(a)
    except RuntimeError as exc:  # singular: should not happen, every sample is attached
        raise InputError(
            f"points: the bone-heat system is singular ({exc}); the cloud may have duplicate points"
        ) from None
    w = lu.solve(rhs)
    return np.clip(w, 0.0, None)


def restrict_and_normalise(
    w: np.ndarray, bone: np.ndarray, hops: np.ndarray, max_hops: int
) -> np.ndarray:
    """Zero the weights of bones farther than ``max_hops`` from each sample's attachment bone, then
    normalise rows (a row with nothing left falls back to its attachment bone)."""
    w = np.where(hops[bone] <= max_hops, w, 0.0)
    s = w.sum(1, keepdims=True)
    empty = s[:, 0] <= 1e-12
    if empty.any():
        w[empty] = 0.0
        w[np.flatnonzero(empty), bone[empty]] = 1.0
        s = w.sum(1, keepdims=True)
    return w / s


def idw_transfer(
    src: np.ndarray, values: np.ndarray, dst: np.ndarray, k: int = 6, power: float = 1.0
) -> np.ndarray:
    """Inverse-distance-weighted transfer of per-source rows values [S, C] to points dst [N, 3]
    from the k nearest sources src [S, 3]; a point that coincides with a source takes its row
    exactly. Rows that sum to 1 keep summing to 1."""
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    values = np.asarray(values, np.float64)
    k = min(k, len(src))
    d, idx = cKDTree(src).query(dst, k=k, workers=-1)
    if k == 1:
        d, idx = d[:, None], idx[:, None]
    scale = float(np.linalg.norm(src.max(0) - src.min(0))) or 1.0
    exact = d[:, 0] <= 1e-12 * scale
    wgt = 1.0 / np.maximum(d, 1e-300) ** power
    wgt[exact] = 0.0
    wgt[exact, 0] = 1.0
    wgt /= wgt.sum(1, keepdims=True)
    return np.einsum("nk,nkc->nc", wgt, values[idx])


def segments_to_joints(w_seg: np.ndarray, owner: np.ndarray, num_joints: int) -> np.ndarray:
    """[N, S] per-segment weights -> [N, J] per-joint weights (each segment's weight to its owner)."""
    out = np.zeros((w_seg.shape[0], num_joints), w_seg.dtype)
    np.add.at(out.T, np.asarray(owner, np.int64), w_seg.T)
    return out


def _laplacian_points(x: np.ndarray, n_neighbors: int):
    import robust_laplacian

    lap, mass = robust_laplacian.point_cloud_laplacian(
        x, mollify_factor=1e-5, n_neighbors=min(n_neighbors, len(x) - 1)
    )
    return lap, np.asarray(mass.diagonal()).ravel()


def _laplacian_mesh(v: np.ndarray, f: np.ndarray):
    import robust_laplacian

    lap, mass = robust_laplacian.mesh_laplacian(np.ascontiguousarray(v), np.ascontiguousarray(f))
    return lap, np.asarray(mass.diagonal()).ravel()


def heat_weights(
    samples: np.ndarray,
    positions: np.ndarray,
    parents: np.ndarray,
    proxy: Proxy | None,
    settings: RigSettings,
    faces: np.ndarray | None = None,
) -> np.ndarray:
    """Per-JOINT heat weights [S, B] on samples [S, 3] (points, or proxy mesh vertices with
    ``faces``) for the joint tree (positions [B, 3], parents [B]); see ``bone_segments``."""
    a, b, owner, ends = bone_segments(positions, parents, settings.leaf_tips)
    nb = len(a)
    if nb == 0:
        raise InputError("skeleton: at least two joints (one bone) are needed for skinning")
    bone, dist = attach(samples, a, b, proxy, settings)
    if faces is None:
        lap, mass = _laplacian_points(samples, settings.laplacian_neighbors)
        if proxy is not None:
            lap = cut_outside_links(lap, samples, proxy)
    else:
        lap, mass = _laplacian_mesh(samples, faces)
    w = heat_solve(lap, mass, bone, dist, nb, settings.heat_c)
    w = restrict_and_normalise(w, bone, bone_hops(ends), settings.blend_hops)
    return segments_to_joints(w, owner, len(parents))


def point_weights(
    points: np.ndarray,
    positions: np.ndarray,
    parents: np.ndarray,
    proxy: Proxy | None,
    settings: RigSettings,
    solve_mask: np.ndarray | None = None,
) -> np.ndarray:
    """Per-JOINT weights [N, B] for every point by the method in ``settings.weights_method``.

    "points": heat solved on (a subsample of at most ``max_solve_points`` of) the points where
    ``solve_mask`` (default all), IDW (k = idw_k) to the rest; "proxy": heat on the proxy mesh,
    IDW to every point."""
    points = np.asarray(points, np.float64)
    if settings.weights_method == "proxy":
        if proxy is None:
            raise InputError(
                "RigSettings.weights_method: 'proxy' needs the proxy mesh (it was not built)"
            )
        wv = heat_weights(proxy.vertices, positions, parents, proxy, settings, faces=proxy.faces)
        # (rows stay normalised: the IDW is a convex combination; not renormalised, so the weights at
        # the proxy vertices are reproduced bit for bit)
        return idw_transfer(proxy.vertices, wv, points, settings.idw_k, settings.idw_power)
    cand = np.flatnonzero(solve_mask) if solve_mask is not None else np.arange(len(points))
    if settings.max_solve_points and len(cand) > settings.max_solve_points:
        rng = np.random.default_rng(settings.seed)
        cand = np.sort(rng.choice(cand, settings.max_solve_points, replace=False))
    ws = heat_weights(points[cand], positions, parents, proxy, settings)
    if len(cand) == len(points):
        return ws
    out = _renorm(idw_transfer(points[cand], ws, points, settings.idw_k, settings.idw_power))
    out[cand] = ws
    return out


def _renorm(w: np.ndarray) -> np.ndarray:
    w = np.clip(w, 0, None)
    return w / np.maximum(w.sum(1, keepdims=True), 1e-300)
