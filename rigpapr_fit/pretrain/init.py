"""Initialization on the surface: a visual hull carved from the multi-view masks.

``carve_visual_hull`` keeps the voxels whose centre projects inside the (dilated) mask of
every view that sees it; ``surface_voxels`` keeps the occupied voxels with an empty
6-neighbour; ``sample_surface_points`` draws points on those voxels with uniform jitter.
``initial_cloud`` chains them, coarse to fine (a coarse carve of a generous box finds the
subject's bounding box, a fine carve of that box gives the hull).

All numpy; arrays are float64 world units unless stated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigpapr_io.errors import InputError

__all__ = [
    "VoxelHull",
    "scene_box",
    "carve_visual_hull",
    "surface_voxels",
    "sample_surface_points",
    "initial_cloud",
]


@dataclass
class VoxelHull:
    """A carved occupancy grid. occupied [X, Y, Z] bool; voxel (i, j, k) has its centre at
    ``lo + (i + 0.5, j + 0.5, k + 0.5) * voxel``; ``lo`` [3]; ``voxel`` edge length."""

    occupied: np.ndarray
    lo: np.ndarray
    voxel: float

    def centres(self, ijk: np.ndarray) -> np.ndarray:
        """[M, 3] world centres of voxel indices ijk [M, 3]."""
        return self.lo + (np.asarray(ijk, dtype=np.float64) + 0.5) * self.voxel

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min [3], max [3]) of the occupied voxels' boxes."""
        ijk = np.argwhere(self.occupied)
        if len(ijk) == 0:
            raise InputError("visual hull is empty: no voxel projects inside every mask")
        return self.lo + ijk.min(0) * self.voxel, self.lo + (ijk.max(0) + 1) * self.voxel


def scene_box(cameras) -> tuple[np.ndarray, float]:
    """(centre [3], half-size) of a cube that holds everything all cameras can see together.

    The centre is the least-squares point nearest to every optical axis; the half-size is the
    largest half-extent of any view's image plane at that point's depth (generous on purpose:
    the coarse carve removes the excess)."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for c in cameras:
        o = c.cam_to_world[:3, 3]
        d = -c.cam_to_world[:3, 2]
        d = d / np.linalg.norm(d)
        p = np.eye(3) - np.outer(d, d)
        a += p
        b += p @ o
    if np.linalg.matrix_rank(a) < 3:
        raise InputError(
            "cameras: all optical axes are parallel; cannot locate the subject for carving"
        )
    centre = np.linalg.solve(a, b)
    half = 0.0
    for c in cameras:
        z = -(c.world_to_cam @ np.append(centre, 1.0))[2]
        if z <= 0:
            continue
        half = max(half, z * 0.5 * max(c.width / c.fx, c.height / c.fy))
    if half <= 0:
        raise InputError("cameras: the subject centre is behind every camera")
    return centre, half


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    import cv2

    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), k) > 0


def carve_visual_hull(
    cameras,
    masks: np.ndarray,
    lo,
    hi,
    resolution: int,
    *,
    dilate_px: int = 0,
    min_views: int | None = None,
) -> VoxelHull:
    """Carve the box [lo, hi] at ``resolution`` voxels along its longest side.

    masks: [V, H, W] bool. A voxel is kept when its centre is in front of, and inside the
    dilated mask of, every view whose image contains its projection, and when at least
    ``min_views`` (default: half the views) see it at all.
    """
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 3 or len(masks) != len(cameras):
        raise ValueError(f"masks: expected [V={len(cameras)}, H, W] bool, got {list(masks.shape)}")
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    ext = hi - lo
    voxel = float(ext.max() / resolution)
    dims = np.maximum(np.ceil(ext / voxel - 1e-9).astype(int), 1)
    ii, jj, kk = np.meshgrid(*(np.arange(n) for n in dims), indexing="ij")
    ijk = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], -1)
    pts = lo + (ijk + 0.5) * voxel
    alive = np.ones(len(pts), bool)
    seen = np.zeros(len(pts), np.int32)
    min_views = (len(cameras) + 1) // 2 if min_views is None else int(min_views)
    for cam, m in zip(cameras, masks):
        idx = np.flatnonzero(alive)
        if len(idx) == 0:
            break
        md = _dilate(m, dilate_px)
        uv, z = cam.project(pts[idx])
        u, v = np.floor(uv[:, 0]), np.floor(uv[:, 1])
        inside = (z > 0) & (u >= 0) & (v >= 0) & (u < cam.width) & (v < cam.height)
        fg = np.zeros(len(idx), bool)
        fg[inside] = md[v[inside].astype(int), u[inside].astype(int)]
        seen[idx[inside]] += 1
        alive[idx[inside & ~fg]] = False
    alive &= seen >= min_views
    return VoxelHull(alive.reshape(tuple(dims)), lo, voxel)


def surface_voxels(hull: VoxelHull) -> np.ndarray:
    """[M, 3] int indices of occupied voxels with at least one empty (or outside) 6-neighbour."""
    occ = np.pad(hull.occupied, 1, constant_values=False)
    core = occ[1:-1, 1:-1, 1:-1]
    interior = core.copy()
    for ax in range(3):
        for sh in (1, -1):
            interior &= np.roll(occ, sh, axis=ax)[1:-1, 1:-1, 1:-1]
    return np.argwhere(core & ~interior)


def sample_surface_points(hull: VoxelHull, n: int, rng: np.random.Generator) -> np.ndarray:
    """[n, 3] float64 points: surface voxels drawn uniformly (without replacement while there are
    enough), each point jittered uniformly inside its voxel."""
    surf = surface_voxels(hull)
    if len(surf) == 0:
        raise InputError("visual hull has no surface voxels (empty carve)")
    pick = rng.choice(len(surf), size=n, replace=n > len(surf))
    return hull.centres(surf[pick]) + (rng.random((n, 3)) - 0.5) * hull.voxel


def initial_cloud(
    cameras,
    masks,
    n_points: int,
    rng: np.random.Generator,
    *,
    resolution: int = 96,
    coarse_resolution: int = 48,
    dilate_px: int = 0,
) -> tuple[np.ndarray, VoxelHull]:
    """Points [n_points, 3] float64 on the carved visual hull's surface, and the fine hull."""
    centre, half = scene_box(cameras)
    coarse = carve_visual_hull(
        cameras, masks, centre - half, centre + half, coarse_resolution, dilate_px=dilate_px
    )
    if not coarse.occupied.any():
        raise InputError(
            "visual hull is empty: no voxel projects inside every mask "
            "(masks and cameras disagree: check transform_matrix convention, OpenGL -Z forward)"
        )
    lo, hi = coarse.bounds
    pad = 1.5 * coarse.voxel
    fine = carve_visual_hull(cameras, masks, lo - pad, hi + pad, resolution, dilate_px=dilate_px)
    if not fine.occupied.any():
        raise InputError("visual hull is empty at the fine resolution")
    return sample_surface_points(fine, n_points, rng), fine
