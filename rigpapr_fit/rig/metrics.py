"""Scoring an auto-rig against a reference rig (an artist's, or a procedural creature's).

Skeleton (MagicArticulate's evaluation, after normalising both rigs into the unit cube of the
reference mesh: centre of its bounding box at the origin, longest side 1):

- CD-J2J: symmetric mean nearest-joint distance, (mean_p min_g + mean_g min_p) / 2;
- CD-J2B: the same between one rig's joints and points sampled along the other rig's bones;
- CD-B2B: the same between the two bone samplings (step 0.005 in the unit cube).

Skinning (RigNet's, with a joint matching since the two rigs have different joints): each
predicted joint is matched to the reference joint whose weights overlap its own the most,
``m(p) = argmax_g sum_i w_pred[i, p] * w_ref[i, g]``; the predicted weights are summed into the
reference joints they match, and compared per point: precision and recall of the influential
joints (weight > ``threshold``), L1 distance of the weight vectors, and the displacement of the
points when the reference clip drives both skins (each predicted joint takes the skinning
transform of the reference joint it matches; so this measures weights + matching, not bone
placement).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def unit_cube(reference_vertices: np.ndarray):
    """(centre [3], scale) mapping the reference mesh's bounding box into the unit cube: x' = (x - c) * s."""
    v = np.asarray(reference_vertices, np.float64)
    lo, hi = v.min(0), v.max(0)
    return 0.5 * (lo + hi), 1.0 / float((hi - lo).max())


def sample_bones(joints: np.ndarray, parents: np.ndarray, step: float) -> np.ndarray:
    """Points along every bone (parent -> child), both ends included, spaced at most ``step``."""
    joints = np.asarray(joints, np.float64)
    out = [joints[:1]]
    for c in range(len(parents)):
        p = int(parents[c])
        if p < 0:
            continue
        a, b = joints[p], joints[c]
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        t = np.linspace(0, 1, n + 1)[:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-neighbour distance (mean_a min_b + mean_b min_a) / 2."""
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(0.5 * (da.mean() + db.mean()))


@dataclass
class SkeletonScore:
    """CD-J2J, CD-J2B, CD-B2B in the reference's unit cube; joint and leaf counts."""

    cd_j2j: float
    cd_j2b: float
    cd_b2b: float
    num_joints: int
    num_reference_joints: int
    num_leaves: int
    num_reference_leaves: int
    leaves_matched: int
    """reference leaves whose nearest predicted leaf (one-to-one, greedy) lies within 0.1 of the unit cube"""


def _leaves(parents) -> np.ndarray:
    parents = np.asarray(parents)
    has = np.zeros(len(parents), bool)
    has[parents[parents >= 0]] = True
    return np.flatnonzero(~has)


def score_skeleton(joints, parents, ref_joints, ref_parents, ref_vertices, step: float = 0.005,
                   leaf_radius: float = 0.1) -> SkeletonScore:
    """Compare a predicted joint tree with a reference one (see the module docstring)."""
    c, s = unit_cube(ref_vertices)
    pj = (np.asarray(joints, np.float64) - c) * s
    gj = (np.asarray(ref_joints, np.float64) - c) * s
    pb = sample_bones(pj, parents, step)
    gb = sample_bones(gj, ref_parents, step)
    j2b = 0.5 * (cKDTree(gb).query(pj)[0].mean() + cKDTree(pb).query(gj)[0].mean())
    pl, gl = _leaves(parents), _leaves(ref_parents)
    d = np.linalg.norm(gj[gl][:, None] - pj[pl][None], axis=2)
    matched = 0
    while d.size and d.min() <= leaf_radius:
        i, j = np.unravel_index(np.argmin(d), d.shape)
        matched += 1
        d[i, :] = np.inf
        d[:, j] = np.inf
    return SkeletonScore(chamfer(pj, gj), float(j2b), chamfer(pb, gb), len(pj), len(gj), len(pl), len(gl), matched)


def match_joints(w_pred: np.ndarray, w_ref: np.ndarray) -> np.ndarray:
    """[Jp] reference joint matched to each predicted joint by weight overlap (joints without
    weight match the reference joint with the largest total weight; they carry nothing)."""
    overlap = np.asarray(w_pred, np.float64).T @ np.asarray(w_ref, np.float64)  # [Jp, Jg]
    return np.argmax(overlap, axis=1)


def map_weights(w_pred: np.ndarray, matching: np.ndarray, num_ref: int) -> np.ndarray:
    """[N, Jg] predicted weights summed into the reference joints they match."""
    out = np.zeros((w_pred.shape[0], num_ref))
    np.add.at(out.T, matching, np.asarray(w_pred, np.float64).T)
    return out


@dataclass
class SkinScore:
    """precision / recall of influential joints (mean over points), L1 (mean over points of the
    summed |dw|), displacement (mean and max, unit cube) under the reference clip."""

    precision: float
    recall: float
    l1: float
    displacement_mean: float = float("nan")
    displacement_max: float = float("nan")


def score_skinning(w_pred: np.ndarray, w_ref: np.ndarray, threshold: float = 0.01, matching=None) -> SkinScore:
    """Compare per-joint weights [N, Jp] with reference weights [N, Jg] (see the module docstring).
    ``matching`` [Jp]: reference joint of each predicted joint (default: ``match_joints``); pass
    ``np.arange(J)`` when both use the same joints."""
    m = match_joints(w_pred, w_ref) if matching is None else np.asarray(matching)
    wm = map_weights(w_pred, m, w_ref.shape[1])
    inf_p, inf_g = wm > threshold, w_ref > threshold
    tp = (inf_p & inf_g).sum(1)
    prec = float(np.mean(tp / np.maximum(inf_p.sum(1), 1)))
    rec = float(np.mean(tp / np.maximum(inf_g.sum(1), 1)))
    return SkinScore(prec, rec, float(np.abs(wm - w_ref).sum(1).mean()))


def displacement(points: np.ndarray, w_mapped: np.ndarray, w_ref: np.ndarray, skin_mats: np.ndarray,
                 scale: float = 1.0):
    """(mean, max) distance between the reference skin and the mapped predicted skin of points [N, 3]
    under skinning matrices [T, Jg, 4, 4], times ``scale`` (e.g. the unit-cube scale)."""
    from .gltf_skin import lbs_numpy

    d = []
    for a in skin_mats:
        d.append(np.linalg.norm(lbs_numpy(points, w_mapped, a) - lbs_numpy(points, w_ref, a), axis=1))
    d = np.concatenate(d) * scale
    return float(d.mean()), float(d.max())


@dataclass
class Reference:
    """A reference subject sampled as a cloud: points [N, 3] on the bind-pose surface (with noise),
    weights [N, Jg] interpolated from the mesh's vertex weights, and the rig they come from."""

    points: np.ndarray
    weights: np.ndarray
    joints: np.ndarray
    parents: np.ndarray
    names: list
    vertices: np.ndarray
    skin: object  # GltfSkin


def reference_from_gltf(path, n_points: int, noise: float = 0.001, seed: int = 0) -> Reference:
    """Sample the bind-pose surface of a skinned glTF (area-uniform, barycentric weights) with Gaussian
    noise of std ``noise`` x the bounding-box diagonal."""
    from .gltf_skin import read_gltf_skin

    sk = read_gltf_skin(path)
    rng = np.random.default_rng(seed)
    tri = sk.vertices[sk.faces]  # [F, 3, 3]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(area), size=n_points, p=area / area.sum())
    u, v = rng.random(n_points), rng.random(n_points)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    bary = np.stack([1 - u - v, u, v], 1)
    pts = np.einsum("nk,nkc->nc", bary, tri[f])
    w = np.einsum("nk,nkj->nj", bary, sk.weights[sk.faces[f]])
    diag = float(np.linalg.norm(sk.vertices.max(0) - sk.vertices.min(0)))
    pts = pts + rng.normal(scale=noise * diag, size=pts.shape)
    return Reference(pts, w, sk.joint_positions, sk.parents, list(sk.joint_names), sk.vertices, sk)
