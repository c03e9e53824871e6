"""Corrupted depth for robustness studies: what a monocular depth model gets wrong, made measurable.

The fit computes its own per-frame depth scale in closed form (docs: data-and-priors.md), so
the interesting corruptions are the ones it must survive: a per-frame scale drift, pixel
noise, and smoothed depth edges (a foreground limb bleeding into the body behind it).
``corrupt_depth`` applies them, in that order of cause (edges, then scale, then noise), to
exact z-depth maps and keeps the convention 0 = no surface (the masks do not change).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DepthCorruption", "DEPTH_CORRUPTIONS", "corrupt_depth"]


@dataclass(frozen=True)
class DepthCorruption:
    """How to corrupt exact depth maps (all zero = unchanged)."""

    scale_drift: float = 0.0
    """Std of the per-frame step of log(scale), a random walk from scale 1 at frame 0: frame f's
    depth is multiplied by exp(sum of f steps). 0.03 drifts by ~3 % per frame."""
    noise: float = 0.0
    """Std of i.i.d. Gaussian noise per pixel, as a fraction of that frame's median depth."""
    edge_sigma_px: float = 0.0
    """Gaussian sigma (pixels) of a mask-normalised blur: depth edges inside the silhouette are
    smoothed (neighbouring surfaces mix), the silhouette itself and the background stay exact."""

    def __post_init__(self):
        for name in ("scale_drift", "noise", "edge_sigma_px"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"DepthCorruption.{name} must be finite and >= 0, got {v}")


DEPTH_CORRUPTIONS: dict[str, DepthCorruption] = {
    "mild": DepthCorruption(scale_drift=0.02, noise=0.005, edge_sigma_px=1.0),
    "strong": DepthCorruption(scale_drift=0.06, noise=0.02, edge_sigma_px=2.5),
}
"""Named corruptions for ``rigpapr synth --corrupt-depth``."""


def _gauss_blur(a: np.ndarray, sigma: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(a, sigma=sigma, mode="constant", cval=0.0, truncate=3.0)


def corrupt_depth(depth, corruption: DepthCorruption, rng: np.random.Generator):
    """Corrupt z-depth maps depth [T, H, W] (0 = no surface).

    Returns (corrupted [T, H, W] float32, scales [T] float64): the per-frame scale factor that
    was applied (``corrupted ~ scales[f] * smoothed depth[f] + noise``). Pixels with depth 0 stay 0.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 3:
        raise ValueError(f"corrupt_depth: depth must be [T, H, W], got {d.shape}")
    n_t = d.shape[0]
    mask = d > 0
    out = d.copy()
    if corruption.edge_sigma_px > 0:
        for f in range(n_t):
            m = mask[f].astype(np.float64)
            num, den = (
                _gauss_blur(d[f] * m, corruption.edge_sigma_px),
                _gauss_blur(m, corruption.edge_sigma_px),
            )
            out[f] = np.where(mask[f], num / np.maximum(den, 1e-12), 0.0)
    steps = (
        rng.normal(0.0, corruption.scale_drift, size=n_t)
        if corruption.scale_drift > 0
        else np.zeros(n_t)
    )
    steps[0] = 0.0
    scales = np.exp(np.cumsum(steps))
    out *= scales[:, None, None]
    if corruption.noise > 0:
        for f in range(n_t):
            if mask[f].any():
                med = float(np.median(out[f][mask[f]]))
                out[f] = np.where(
                    mask[f],
                    out[f] + rng.normal(0.0, corruption.noise * med, size=out[f].shape),
                    0.0,
                )
    out = np.where(mask, np.maximum(out, 1e-6), 0.0)
    return out.astype(np.float32), scales
