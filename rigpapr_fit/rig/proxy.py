"""The transient proxy: a watertight, single-component mesh of the cloud, by voxel closing.

Steps (measured in benchmarks/rig_results.md): drop statistical outliers; voxelise the
points on a grid; dilate by a closing radius r (from the voxel size and the point spacing);
fill holes, and the empty voxels enclosed from (almost) every direction when they add up to an
interior (a leaky shell, e.g. a trained cloud: hole filling leaves it hollow), growing r until
an interior is really enclosed; the closed solid is ``EDT(filled) > r`` (the erosion by r); limbs
thinner than the point spacing, which the erosion lost, are put back as thin tubes along the
curve skeleton of ``filled``; the largest component is kept; marching cubes
on the smooth field ``EDT(filled) - r`` gives the surface. The proxy is only used to initialise
the rig (skeleton, visibility, optional mesh-based heat) and is then discarded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from rigpapr_io.errors import InputError

from .settings import RigSettings


@dataclass
class Proxy:
    """A voxel solid and its surface mesh.

    vertices [V, 3] float64 and faces [F, 3] int64 (outward-facing, watertight, one component);
    field [X, Y, Z] float32: EDT of the filled dilation minus r, in voxels (> 0 inside the solid);
    solid [X, Y, Z] bool: the kept component of the closed solid; origin [3]: world position of
    voxel (0, 0, 0)'s corner; voxel: edge length; radius_voxels: the closing radius used;
    inliers [N] bool: the points kept by outlier removal; spacing: median 6th-neighbour distance;
    thin [X, Y, Z] bool (or None): the thin limbs that the erosion lost, put back as tubes."""

    vertices: np.ndarray
    faces: np.ndarray
    field: np.ndarray
    solid: np.ndarray
    origin: np.ndarray
    voxel: float
    radius_voxels: float
    inliers: np.ndarray
    spacing: float
    thin: np.ndarray | None = None

    def to_grid(self, x: np.ndarray) -> np.ndarray:
        """World [..., 3] -> continuous voxel coordinates [..., 3] (voxel centres at integers)."""
        return (np.asarray(x, np.float64) - self.origin) / self.voxel - 0.5

    def to_world(self, g: np.ndarray) -> np.ndarray:
        return self.origin + (np.asarray(g, np.float64) + 0.5) * self.voxel

    def inside(self, x: np.ndarray, tolerance_voxels: float = 0.0) -> np.ndarray:
        """[...] bool: world points whose nearest voxel lies in the solid grown by ``tolerance_voxels``."""
        g = np.rint(self.to_grid(x)).astype(np.int64)
        shape = np.array(self.field.shape)
        ok = np.all((g >= 0) & (g < shape), axis=-1)
        g = np.clip(g, 0, shape - 1)
        f = self.field[g[..., 0], g[..., 1], g[..., 2]]
        sol = self.solid[g[..., 0], g[..., 1], g[..., 2]] | ((f > -tolerance_voxels) & (f <= 0))
        return ok & sol

    def medial_radius(self, x: np.ndarray) -> np.ndarray:
        """[...] distance (world units) from points inside the solid to its surface (0 outside)."""
        g = np.clip(np.rint(self.to_grid(x)).astype(np.int64), 0, np.array(self.field.shape) - 1)
        return np.maximum(self.field[g[..., 0], g[..., 1], g[..., 2]], 0.0) * self.voxel

    def trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def check_points(points, min_points: int = 10, name: str = "points") -> np.ndarray:
    """Validate a cloud: [N, 3] finite, at least ``min_points`` distinct points, not flat.

    Returns float64 [N, 3]. Raises InputError naming ``name`` and what was expected."""
    if hasattr(points, "detach"):
        points = points.detach().cpu().numpy()
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot be read as a float array [N, 3]: {exc}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name}: expected shape [N, 3], got {list(p.shape)}")
    if len(p) == 0:
        raise InputError(f"{name}: the cloud is empty (expected at least {min_points} points)")
    bad = ~np.all(np.isfinite(p), axis=1)
    if bad.any():
        raise InputError(
            f"{name}: {int(bad.sum())} points have NaN/inf coordinates (first: index {int(np.flatnonzero(bad)[0])})"
        )
    if len(p) < min_points:
        raise InputError(
            f"{name}: {len(p)} points is too few to rig (expected at least {min_points})"
        )
    c = p - p.mean(0)
    sv = np.linalg.svd(c[:: max(1, len(c) // 20000)], compute_uv=False)
    if sv[0] <= 0:
        raise InputError(f"{name}: all points coincide")
    if sv[2] < 1e-3 * sv[0]:
        raise InputError(
            f"{name}: the cloud is flat (thickness {sv[2] / sv[0]:.2e} of its length); "
            "a solid subject is expected"
        )
    return p


def remove_outliers(points: np.ndarray, k: int, n_std: float, ratio: float, sparse: bool = False):
    """(inlier mask [N], median 6th-neighbour spacing of the inliers).

    A point is an outlier when its mean k-NN distance is above mean + n_std * std over the cloud
    (global), or above ``ratio`` times the median of its neighbours' own mean k-NN distances
    (local: isolated points near the surface; unaffected by uneven density). With ``sparse`` (a
    cloud coarse for the proxy grid), a local outlier must also be above ``ratio`` times the
    cloud's median: the thin limbs of such a cloud are lines of a few points, whose local ratio
    fluctuates past the threshold for many genuine points and would thin them out further."""
    tree = cKDTree(points)
    kk = min(max(k, 6) + 1, len(points))
    d, nb = tree.query(points, k=kk, workers=-1)
    mean_k = d[:, 1 : k + 1].mean(1)
    keep = mean_k <= mean_k.mean() + n_std * mean_k.std()
    local = mean_k <= ratio * np.median(mean_k[nb[:, 1 : k + 1]], axis=1)
    if sparse:
        local |= mean_k <= ratio * float(np.median(mean_k))
    keep &= local
    spacing = float(np.median(d[keep, min(6, kk - 1)]))
    return keep, spacing


def build_proxy(points: np.ndarray, settings: RigSettings) -> Proxy:
    """The proxy of a validated cloud [N, 3] (see ``check_points``)."""
    from skimage import measure

    p = np.asarray(points, np.float64)
    keep, spacing = remove_outliers(
        p, settings.outlier_neighbors, settings.outlier_std, settings.outlier_ratio
    )
    q = p[keep]
    voxel = float((q.max(0) - q.min(0)).max() / settings.grid)
    sparse = settings.close_radius_spacing * spacing > settings.close_radius_voxels * voxel
    if sparse:
        # the points are sparse for the grid (the closing radius is set by their spacing)
        keep, spacing = remove_outliers(
            p, settings.outlier_neighbors, settings.outlier_std, settings.outlier_ratio, sparse=True
        )
        q = p[keep]
    lo, hi = q.min(0), q.max(0)
    ext = hi - lo
    voxel = float(ext.max() / settings.grid)
    base_r = max(settings.close_radius_voxels, settings.close_radius_spacing * spacing / voxel)
    pad = int(np.ceil(base_r * max(settings.close_growth))) + 3
    origin = lo - pad * voxel
    shape = np.ceil(ext / voxel).astype(np.int64) + 1 + 2 * pad
    idx = np.floor((q - origin) / voxel).astype(np.int64)
    idx = np.clip(idx, 0, shape - 1)
    occ = np.zeros(shape, bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    dist_out = ndimage.distance_transform_edt(~occ).astype(
        np.float32
    )  # voxels to the nearest point
    r = base_r
    for g in settings.close_growth:
        r = base_r * g
        dil = dist_out <= r
        filled = ndimage.binary_fill_holes(dil)
        if settings.seal_factor > 1:
            # interiors that only a larger radius R encloses (a limb whose shell has a gap): their deep
            # part (farther than R from every point) grown back by R - r, so tubes are filled but a
            # gap between two limbs (every voxel there is within R of a point) is not bridged
            big_r = settings.seal_factor * r
            deep = ndimage.binary_fill_holes(dist_out <= big_r) & (dist_out > big_r) & ~filled
            if deep.any():
                grow = ndimage.distance_transform_edt(~deep) <= big_r - r + 0.5
                filled = ndimage.binary_fill_holes(filled | grow)
        if settings.enclosed_fraction <= 1:
            # a sparse shell (a trained cloud) has gaps that connect its hollow inside to the
            # outside, so hole filling leaves it hollow and the solid would be a thin skin: fill
            # the empty voxels that see the dilated cloud in (almost) every direction; only when
            # they add up to an interior (a leaky shell), not for the odd enclosed nook of a
            # well-sampled surface (a crotch between touching thighs), which stays as it was
            need = int(np.ceil(settings.enclosed_fraction * len(_DIRECTIONS) - 1e-9))
            pocket = ~filled & (_ray_hits(filled) >= need)
            if pocket.sum() > settings.enclosed_min_fraction * filled.sum():
                filled = ndimage.binary_fill_holes(filled | pocket)
        # enclosed when eroding the closed solid back by r leaves a core: true for a closed shell
        # (its filled interior) and for a volumetric cloud (a trained PAPR cloud keeps points
        # inside the subject, so its dilation is solid before any hole filling), false for an
        # open shell, whose dilation is a 2r-thick skin that erodes to nothing
        edt_filled = ndimage.distance_transform_edt(filled).astype(np.float32)
        core = int((edt_filled > r + 1.0).sum())
        if core > settings.interior_fraction * filled.sum():
            break
    else:
        raise InputError(
            f"points: the cloud does not enclose a volume even with a closing radius of {r:.1f} voxels "
            f"({r * voxel:.4g} units); is it a surface sample of a solid subject?"
        )
    field = edt_filled - np.float32(r)
    solid = field > 0
    thin = np.zeros(field.shape, bool)
    if settings.thin_parts:
        from skimage.morphology import skeletonize

        # a limb thinner than the point spacing (the legs of a sparse trained cloud) dilates to a
        # tube of radius ~r, and eroding that leaves nothing or loose pieces, but the curve
        # skeleton of the closing before its erosion still runs along it
        curve = skeletonize(filled).astype(bool)
        added, thin = recover_thin(solid, curve, settings.thin_min_length * r)
        if added.any():
            # tubes along the curve through the kept appendages and into the solid they hang from,
            # so that they are joined to it face to face (the solid's components are 6-connected)
            near = ndimage.binary_dilation(thin, np.ones((3, 3, 3), bool), iterations=2)
            axis = (added | (curve & solid)) & near
            tube = np.float32(settings.thin_radius_voxels) - ndimage.distance_transform_edt(
                ~axis
            ).astype(np.float32)
            field = np.maximum(field, tube)
            thin |= tube > 0
            solid = field > 0
    lab, n = ndimage.label(solid)
    if n == 0:
        raise InputError(
            "points: the closed solid is empty (the cloud is too thin for the proxy grid; raise RigSettings.grid)"
        )
    if n > 1:
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        solid = lab == int(np.argmax(sizes))
        field = np.where(solid | (field <= 0), field, -field)  # other components pushed outside
    verts, faces, _, _ = measure.marching_cubes(field, level=0.0, allow_degenerate=False)
    verts = origin + (verts.astype(np.float64) + 0.5) * voxel
    verts, faces = _largest_mesh_component(verts, faces.astype(np.int64))
    tri = verts[faces]
    signed_volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    if signed_volume < 0:  # outward-facing triangles
        faces = np.ascontiguousarray(faces[:, ::-1])
    return Proxy(verts, faces, field, solid, origin, voxel, float(r), keep, spacing, thin & solid)


def recover_thin(base: np.ndarray, curve: np.ndarray, min_reach: float, structure=None):
    """(added, parts), [X, Y, Z] bool: what a solid ``base`` lost of a region that the curve
    skeleton ``curve`` runs through, as curve voxels.

    The curve is followed out of the largest component of ``base`` (components by ``structure``,
    as ``ndimage.label``; the curve by 26-connectivity) through what ``base`` lacks and its loose
    pieces; of the appendages this makes, only those reaching at least ``min_reach`` voxels away
    from the component are kept: a lost limb, or a part cut off at a thin neck, but not the
    thinning's stubs at the surface or small pieces beside a limb. ``added``: their curve voxels
    outside ``base``; ``parts``: the whole appendages (with their pieces of ``base``)."""
    none = np.zeros(base.shape, bool)
    comp, n = ndimage.label(base, structure=structure)
    if n == 0 or not (curve & ~base).any():
        return none, none
    sizes = np.bincount(comp.ravel())
    sizes[0] = 0
    main = comp == int(np.argmax(sizes))
    box = np.ones((3, 3, 3), bool)
    hang, n_hang = ndimage.label((base | curve) & ~main, structure=box)
    idx = np.arange(1, n_hang + 1)
    reach = np.asarray(ndimage.maximum(ndimage.distance_transform_edt(~main), hang, idx))
    ok = np.zeros(n_hang + 1, bool)
    ok[1:] = (reach >= min_reach) & (np.asarray(ndimage.sum(curve & ~base, hang, idx)) > 0)
    # where it touches main: at one place (a limb), or at places far apart (a bridge that the
    # closing made across a gap, e.g. between touching thighs: kept only if it reaches out twice
    # as far, as two limbs whose ends touch do)
    contact = hang * ndimage.binary_dilation(main, box)
    places, n_places = ndimage.label(contact > 0, structure=box)
    if n_places:
        at = np.arange(1, n_places + 1)
        owner = np.asarray(ndimage.maximum(contact, places, at)).astype(
            np.int64
        )  # a place lies in one appendage
        centre = np.asarray(ndimage.center_of_mass(contact > 0, places, at)).reshape(-1, 3)
        for h in np.unique(owner):
            c = centre[owner == h]
            if ok[h] and len(c) >= 2 and reach[h - 1] < 2 * min_reach:
                if np.linalg.norm(c[:, None] - c[None], axis=2).max() > min_reach:
                    ok[h] = False
    ok[1:] &= np.asarray(ndimage.maximum(contact > 0, hang, idx)) > 0  # hangs from main
    keep = ok[hang]
    return curve & ~base & keep, keep


_DIRECTIONS = [
    (i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)
]


def _ray_hits(occ: np.ndarray) -> np.ndarray:
    """[X, Y, Z] uint8: in how many of the 26 grid directions a ray from each voxel (the voxel
    itself excluded) meets an occupied voxel. One sweep per direction: hit(x) = occ(x+d) | hit(x+d)."""
    count = np.zeros(occ.shape, np.uint8)
    for d in _DIRECTIONS:
        ax = next(a for a in range(3) if d[a] != 0)  # sweep slice by slice along this axis
        o = np.moveaxis(occ, ax, 0)
        hit = np.zeros(o.shape, bool)
        du, dv = (d[a] for a in range(3) if a != ax)
        nu, nv = o.shape[1], o.shape[2]
        # slice position (u, v) takes the value of (u + du, v + dv) in the next slice
        dst = (slice(max(0, -du), nu - max(0, du)), slice(max(0, -dv), nv - max(0, dv)))
        src = (slice(max(0, du), nu - max(0, -du)), slice(max(0, dv), nv - max(0, -dv)))
        order = range(o.shape[0] - 2, -1, -1) if d[ax] > 0 else range(1, o.shape[0])
        for s in order:
            nxt = o[s + d[ax]] | hit[s + d[ax]]
            hit[s][dst] = nxt[src]
        count += np.moveaxis(hit, 0, ax)
    return count


def _largest_mesh_component(v: np.ndarray, f: np.ndarray):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(v)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    nc, lab = connected_components(g, directed=False)
    if nc == 1:
        return v, f
    big = np.argmax(np.bincount(lab[f[:, 0]], minlength=nc))
    fk = f[lab[f[:, 0]] == big]
    used = np.unique(fk)
    remap = -np.ones(n, np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[fk]
