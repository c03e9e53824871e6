"""A compiled LBS for the numpy path (``RiggedPointAsset.pose``): one fused loop per point,
parallel over points, float64 accumulation. ``rigpapr_io.kinematics.lbs`` is its twin
(differentiable torch) and the oracle in tests."""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a declared dependency
    numba = None


if numba is not None:

    @numba.njit(parallel=True, fastmath=False, cache=True)
    def _lbs_kernel(points, idx, w, mats, out):  # pragma: no cover - compiled
        n, k = idx.shape
        for i in numba.prange(n):
            m = np.zeros(12)
            for s in range(k):
                ws = w[i, s]
                if ws == 0.0:
                    continue
                j = idx[i, s]
                for r in range(3):
                    for c in range(4):
                        m[r * 4 + c] += ws * mats[j, r, c]
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            for r in range(3):
                out[i, r] = m[r * 4] * x + m[r * 4 + 1] * y + m[r * 4 + 2] * z + m[r * 4 + 3]


def lbs_numpy(
    points: np.ndarray, joint_indices: np.ndarray, joint_weights: np.ndarray, skin_mats: np.ndarray
) -> np.ndarray:
    """points [N,3] float32, joint_indices [N,K] int, joint_weights [N,K] float32, skin_mats [B,4,4]
    float64 -> [N,3] float32."""
    points = np.ascontiguousarray(points, dtype=np.float32)
    idx = np.ascontiguousarray(joint_indices, dtype=np.int32)
    w = np.ascontiguousarray(joint_weights, dtype=np.float32)
    mats = np.ascontiguousarray(skin_mats, dtype=np.float64)
    if numba is None:
        import torch

        from .kinematics import lbs

        return (
            lbs(
                torch.from_numpy(points).double(),
                torch.from_numpy(idx).long(),
                torch.from_numpy(w).double(),
                torch.from_numpy(mats),
            )
            .float()
            .numpy()
        )
    out = np.empty((len(points), 3), np.float32)
    _lbs_kernel(points, idx, w, mats, out)
    return out
