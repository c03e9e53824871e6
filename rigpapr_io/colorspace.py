"""sRGB transfer functions (IEC 61966-2-1). Images (PNG, the renderer's output) hold sRGB-encoded
values; ``points.colors`` are linear, as glTF ``COLOR_0`` and USD ``displayColor`` are
(docs/conventions.md)."""

from __future__ import annotations

import numpy as np


def srgb_to_linear(c) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear, same shape, float64 (inputs clipped to [0, 1])."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c) -> np.ndarray:
    """Linear values in [0, 1] -> sRGB-encoded, same shape, float64 (inputs clipped to [0, 1])."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
