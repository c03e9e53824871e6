"""Metrics of the evaluation: image quality (PSNR, SSIM, optional LPIPS - from
``rigpapr_fit.losses``, one implementation in the project) and Chamfer distance.

Chamfer distance, the definition used everywhere in RigPAPR's reports::

    CD(X, Y) = mean_{x in X} min_{y in Y} |x - y|^2 / D^2  +  mean_{y in Y} min_{x in X} |x - y|^2 / D^2

the sum over both directions of the mean *squared* nearest-neighbour distance, with all lengths in
units of ``D``, the diagonal of the ground-truth surface's axis-aligned bounding box at the binding
frame (so a subject normalised to a unit bounding-box diagonal; dimensionless, comparable across
subjects of any size). ``X`` are the asset's deformed points, ``Y`` the skinned ground-truth surface
samples. Reported beside it, for reading in plain terms, the symmetric mean *unsquared* distance
``0.5 (mean_x min_y |x - y| + mean_y min_x |x - y|) / D`` ("mean surface distance, fraction of D").
Nearest neighbours are exact (k-d tree in float64).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rigpapr_io.errors import InputError

__all__ = [
    "ChamferResult",
    "chamfer",
    "bbox_diagonal",
    "image_metrics",
    "ImageMetrics",
    "LpipsMetric",
]


@dataclass
class ChamferResult:
    """chamfer: CD as defined in the module docstring (squared, both directions summed, units of D);
    mean_distance: symmetric mean unsquared NN distance in units of D;
    pred_to_gt, gt_to_pred: the two directed mean squared distances (units of D^2)."""

    chamfer: float
    mean_distance: float
    pred_to_gt: float
    gt_to_pred: float


def bbox_diagonal(points) -> float:
    """Diagonal length of the axis-aligned bounding box of points [N, 3]."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def _nn_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(b).query(a, k=1)
    return d


def chamfer(pred, gt, scale: float) -> ChamferResult:
    """Chamfer distance between pred [N, 3] and gt [S, 3], lengths divided by ``scale`` (D)."""
    x = np.asarray(pred, dtype=np.float64)
    y = np.asarray(gt, dtype=np.float64)
    for name, a in (("pred", x), ("gt", y)):
        if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
            raise InputError(
                f"chamfer: {name} must be a non-empty [N, 3] array, got {list(a.shape)}"
            )
        if not np.all(np.isfinite(a)):
            raise InputError(f"chamfer: {name} contains non-finite values")
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"chamfer: scale must be > 0, got {scale}")
    dxy = _nn_dist(x, y) / scale
    dyx = _nn_dist(y, x) / scale
    a, b = float(np.mean(dxy**2)), float(np.mean(dyx**2))
    return ChamferResult(a + b, 0.5 * (float(dxy.mean()) + float(dyx.mean())), a, b)


@dataclass
class ImageMetrics:
    """psnr (dB), ssim, lpips (None when LPIPS is absent) of one image pair."""

    psnr: float
    ssim: float
    lpips: float | None


class LpipsMetric:
    """LPIPS where the complete weights are available on this machine, else absent with the reason
    (``status``); never replaced by another metric."""

    def __init__(self, device=None, net: str = "vgg"):
        from rigpapr_fit.losses import LpipsUnavailable, load_lpips

        self.fn = None
        try:
            self.fn = load_lpips(net, device=device)
            self.status = f"available (lpips {net})"
        except LpipsUnavailable as exc:
            self.status = f"absent: {exc}"

    @property
    def available(self) -> bool:
        return self.fn is not None

    def __call__(self, pred: torch.Tensor, target: torch.Tensor) -> float | None:
        if self.fn is None:
            return None
        with torch.no_grad():
            return float(self.fn(pred[None], target[None]).reshape(-1)[0])


def image_metrics(pred, target, lpips: LpipsMetric | None = None) -> ImageMetrics:
    """PSNR / SSIM (rigpapr_fit.losses) / LPIPS of pred vs target, [H, W, 3] in [0, 1] (numpy or torch)."""
    from rigpapr_fit.losses import psnr, ssim

    p = torch.as_tensor(np.asarray(pred) if not isinstance(pred, torch.Tensor) else pred)
    t = torch.as_tensor(np.asarray(target) if not isinstance(target, torch.Tensor) else target)
    if p.shape != t.shape or p.ndim != 3 or p.shape[-1] != 3:
        raise InputError(
            f"image_metrics: expected two [H, W, 3] images of the same shape, got {list(p.shape)} "
            f"and {list(t.shape)}"
        )
    t = t.to(device=p.device, dtype=p.dtype if p.is_floating_point() else torch.float32)
    p = p.to(t.dtype)
    with torch.no_grad():
        ps = float(psnr(p, t))
        ss = float(ssim(p, t)) if min(p.shape[0], p.shape[1]) >= 11 else float("nan")
    return ImageMetrics(ps, ss, lpips(p, t) if lpips is not None else None)
