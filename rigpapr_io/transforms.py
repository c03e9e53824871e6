"""Rotations and transforms on the numpy side (float64 arrays; quaternions wxyz, docs/conventions.md)."""
from __future__ import annotations

import numpy as np


def compose_trs_np(t, q, s) -> np.ndarray:
    """Local T·R·S [..., 4, 4] float64 (column vectors) from t [..., 3], q [..., 4] wxyz, s [..., 3]."""
    import torch

    from .kinematics import compose_trs

    f64 = torch.float64
    return compose_trs(torch.as_tensor(np.asarray(t), dtype=f64), torch.as_tensor(np.asarray(q), dtype=f64),
                       torch.as_tensor(np.asarray(s), dtype=f64)).numpy()


def decompose_trs_np(m: np.ndarray, where: str = "matrix"):
    """Column-vector [B, 4, 4] -> (t [B,3], q [B,4] wxyz, s [B,3]) float64 with local = T·R·S.

    Raises ValueError naming ``where`` for sheared or singular matrices (not a TRS)."""
    import torch

    from .kinematics import matrix_to_quat

    m = np.asarray(m, dtype=np.float64)
    t = m[:, :3, 3].copy()
    rs = m[:, :3, :3]
    s = np.linalg.norm(rs, axis=1)  # R·diag(s) scales the columns of R
    if np.any(s < 1e-12):
        raise ValueError(f"{where}: singular transform (zero scale) at joint {int(np.argwhere(s < 1e-12)[0][0])}")
    neg = np.linalg.det(rs) < 0
    s[neg, 0] *= -1
    r = rs / s[:, None, :]
    err = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2)) if len(r) else np.zeros(0)
    if np.any(err > 1e-4):
        raise ValueError(f"{where}: joint {int(np.argmax(err))} is sheared (not a translate-rotate-scale)")
    q = matrix_to_quat(torch.as_tensor(r)).numpy()
    return t, q, s
