"""Rotations, forward kinematics and linear blend skinning as pure torch functions.

Conventions (docs/conventions.md): quaternions (w, x, y, z); column vectors;
4x4 matrices with translation in the last column; joints ordered parents first.
Every function is differentiable, keeps the device and dtype of its inputs and
accepts arbitrary leading batch dimensions where noted.
"""

from __future__ import annotations

import torch

__all__ = [
    "quat_normalize",
    "quat_multiply",
    "quat_conjugate",
    "quat_to_matrix",
    "matrix_to_quat",
    "axis_angle_to_matrix",
    "axis_angle_to_quat",
    "quat_to_axis_angle",
    "quat_slerp",
    "compose_trs",
    "forward_kinematics",
    "skinning_matrices",
    "lbs",
    "lbs_dense",
]


def _check_last(x: torch.Tensor, n: int, name: str) -> None:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if x.shape[-1] != n:
        raise ValueError(f"{name}: expected shape [..., {n}], got {tuple(x.shape)}")


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """q: [..., 4] -> unit quaternion [..., 4]."""
    _check_last(q, 4, "q")
    return q / q.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(q.dtype).tiny)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a*b (apply b, then a). a, b: [..., 4] wxyz."""
    _check_last(a, 4, "a")
    _check_last(b, 4, "b")
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    _check_last(q, 4, "q")
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """q: [..., 4] wxyz (normalized here) -> rotation matrix [..., 3, 3]."""
    q = quat_normalize(q)
    w, x, y, z = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    m = torch.stack(
        [
            1 - 2 * (yy + zz),
            2 * (xy - wz),
            2 * (xz + wy),
            2 * (xy + wz),
            1 - 2 * (xx + zz),
            2 * (yz - wx),
            2 * (xz - wy),
            2 * (yz + wx),
            1 - 2 * (xx + yy),
        ],
        dim=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrix [..., 3, 3] -> unit quaternion [..., 4] wxyz with w >= 0.

    Picks, per matrix, the best-conditioned of the four Shepperd candidates.
    """
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"m: expected shape [..., 3, 3], got {tuple(m.shape)}")
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # 4*q_i^2 for i = w, x, y, z
    sq = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1
    )
    r = torch.sqrt(sq.clamp_min(1e-12))  # 2|q_i|
    cand = torch.stack(
        [
            torch.stack([r[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1) / (2 * r[..., 0:1]),
            torch.stack([m21 - m12, r[..., 1] ** 2, m10 + m01, m02 + m20], -1) / (2 * r[..., 1:2]),
            torch.stack([m02 - m20, m10 + m01, r[..., 2] ** 2, m21 + m12], -1) / (2 * r[..., 2:3]),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, r[..., 3] ** 2], -1) / (2 * r[..., 3:4]),
        ],
        dim=-2,
    )  # [..., 4, 4]
    best = sq.argmax(dim=-1, keepdim=True)
    q = torch.gather(cand, -2, best.unsqueeze(-1).expand(best.shape[:-1] + (1, 4))).squeeze(-2)
    q = torch.where(q[..., :1] < 0, -q, q)
    return quat_normalize(q)


def axis_angle_to_matrix(w: torch.Tensor) -> torch.Tensor:
    """Axis-angle [..., 3] -> rotation matrix [..., 3, 3] (Rodrigues; Taylor series near 0,
    so the gradient at the zero rotation is exact)."""
    _check_last(w, 3, "axis_angle")
    th2 = (w * w).sum(-1, keepdim=True)
    small = th2 < 1e-8
    th2s = torch.where(small, torch.ones_like(th2), th2)
    th = torch.sqrt(th2s)
    a = torch.where(small, 1 - th2 / 6 + th2 * th2 / 120, torch.sin(th) / th)
    b = torch.where(small, 0.5 - th2 / 24 + th2 * th2 / 720, (1 - torch.cos(th)) / th2s)
    x, y, z = w.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(w.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(k.shape)
    return eye + a[..., None] * k + b[..., None] * (k @ k)


def axis_angle_to_quat(w: torch.Tensor) -> torch.Tensor:
    """Axis-angle [..., 3] -> quaternion [..., 4] wxyz."""
    _check_last(w, 3, "axis_angle")
    th2 = (w * w).sum(-1, keepdim=True)
    small = th2 < 1e-8
    th = torch.sqrt(torch.where(small, torch.ones_like(th2), th2))
    s = torch.where(small, 0.5 - th2 / 48, torch.sin(th / 2) / th)
    c = torch.where(small, 1 - th2 / 8, torch.cos(th / 2))
    return torch.cat([c, s * w], dim=-1)


def quat_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """Quaternion [..., 4] wxyz -> axis-angle [..., 3] with angle in [0, pi]."""
    q = quat_normalize(q)
    q = torch.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s2 = (v * v).sum(-1, keepdim=True)
    small = s2 < 1e-12
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    w = q[..., :1]
    ang = 2 * torch.atan2(s, w)
    w_safe = torch.where(small, w, torch.ones_like(w))  # the series branch only; w = 0 at angle pi
    scale = torch.where(small, 2 / w_safe * (1 - s2 / (3 * w_safe**2)), ang / s)
    return v * scale


def quat_slerp(a: torch.Tensor, b: torch.Tensor, t) -> torch.Tensor:
    """Spherical interpolation between unit quaternions a, b [..., 4] at t in [0, 1] (shortest arc)."""
    a, b = quat_normalize(a), quat_normalize(b)
    t = torch.as_tensor(t, dtype=a.dtype, device=a.device)
    d = (a * b).sum(-1, keepdim=True)
    b = torch.where(d < 0, -b, b)
    d = d.abs().clamp(max=1.0)
    with torch.no_grad():  # which branch: decided without a gradient (acos has none at d = 1)
        lin = torch.sin(torch.acos(d)) < 1e-6
    th = torch.acos(
        torch.where(lin, torch.zeros_like(d), d)
    )  # the linear branch never sees acos(1)
    sin_th = torch.sin(th)
    sin_safe = torch.where(lin, torch.ones_like(sin_th), sin_th)
    wa = torch.where(lin, 1 - t, torch.sin((1 - t) * th) / sin_safe)
    wb = torch.where(lin, t, torch.sin(t * th) / sin_safe)
    return quat_normalize(wa * a + wb * b)


def compose_trs(t: torch.Tensor, rot: torch.Tensor, s: torch.Tensor | None = None) -> torch.Tensor:
    """Local transform T·R·S as [..., 4, 4].

    t: [..., 3] translation; rot: [..., 4] quaternion wxyz or [..., 3, 3] matrix; s: [..., 3] scale or None.
    """
    _check_last(t, 3, "t")
    r = quat_to_matrix(rot) if rot.shape[-1] == 4 else rot
    if s is not None:
        _check_last(s, 3, "s")
        r = r * s[..., None, :]
    top = torch.cat([r, t[..., :, None]], dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


def forward_kinematics(parents, local: torch.Tensor) -> torch.Tensor:
    """World transforms from local ones.

    parents: sequence of B ints, parents[0] == -1, parents[b] < b.
    local: [..., B, 4, 4] joint-local transforms. Returns world [..., B, 4, 4].
    """
    parents = [int(p) for p in (parents.tolist() if hasattr(parents, "tolist") else parents)]
    if local.shape[-2:] != (4, 4) or local.shape[-3] != len(parents):
        raise ValueError(
            f"local: expected shape [..., {len(parents)}, 4, 4], got {tuple(local.shape)}"
        )
    world: list[torch.Tensor] = []
    for b, p in enumerate(parents):
        if p < 0:
            world.append(local[..., b, :, :])
        else:
            if p >= b:
                raise ValueError(
                    f"parents: joint {b} has parent {p}; parents must come before children"
                )
            world.append(world[p] @ local[..., b, :, :])
    return torch.stack(world, dim=-3)


def skinning_matrices(world: torch.Tensor, inv_bind: torch.Tensor) -> torch.Tensor:
    """A_b = world_b @ inv(bind_b). world: [..., B, 4, 4]; inv_bind: [B, 4, 4]."""
    return world @ inv_bind


def lbs(
    points: torch.Tensor,
    joint_indices: torch.Tensor,
    joint_weights: torch.Tensor,
    skin_mats: torch.Tensor,
    chunk: int = 262144,
) -> torch.Tensor:
    """Linear blend skinning with top-K influences.

    points: [N, 3] bind-space positions; joint_indices: [N, K] long; joint_weights: [N, K];
    skin_mats: [B, 4, 4] skinning matrices (or [T, B, 4, 4] for several frames at once).
    Returns [N, 3] (or [T, N, 3]).
    """
    _check_last(points, 3, "points")
    if joint_indices.shape != joint_weights.shape or joint_indices.shape[0] != points.shape[0]:
        raise ValueError(
            f"joint_indices {tuple(joint_indices.shape)} and joint_weights "
            f"{tuple(joint_weights.shape)} must both be [N={points.shape[0]}, K]"
        )
    a = skin_mats[..., :3, :]  # [..., B, 3, 4]
    a = a.reshape(a.shape[:-2] + (12,))  # [..., B, 12]
    idx = joint_indices.long()
    outs = []
    for s in range(0, points.shape[0], chunk):
        i, w, p = (
            idx[s : s + chunk],
            joint_weights[s : s + chunk].to(a.dtype),
            points[s : s + chunk].to(a.dtype),
        )
        m = None
        for k in range(i.shape[1]):
            term = a[..., i[:, k], :] * w[:, k, None]
            m = term if m is None else m + term
        m = m.reshape(m.shape[:-1] + (3, 4))
        outs.append((m[..., :3] @ p[..., None]).squeeze(-1) + m[..., 3])
    return torch.cat(outs, dim=-2)


def lbs_dense(points: torch.Tensor, weights: torch.Tensor, skin_mats: torch.Tensor) -> torch.Tensor:
    """LBS with dense weights. points: [N, 3]; weights: [N, B]; skin_mats: [..., B, 4, 4] -> [..., N, 3]."""
    _check_last(points, 3, "points")
    if weights.shape[0] != points.shape[0] or weights.shape[-1] != skin_mats.shape[-3]:
        raise ValueError(
            f"weights: expected [N={points.shape[0]}, B={skin_mats.shape[-3]}], got {tuple(weights.shape)}"
        )
    a = skin_mats[..., :3, :].reshape(skin_mats.shape[:-3] + (skin_mats.shape[-3], 12))
    m = (weights.to(a.dtype) @ a).reshape(skin_mats.shape[:-3] + (points.shape[0], 3, 4))
    p = points.to(a.dtype)
    return (m[..., :3] @ p[..., None]).squeeze(-1) + m[..., 3]
