"""The deformation model of the fit: the rig as torch tensors, pose parameters -> skinning
matrices -> LBS, all differentiable and on the input's device.

Pose parametrisation (the fit's one definition):

- the *base* pose is the bind pose: ``base_b = inv(bind_parent(b)) @ bind_b`` split into a local
  translation ``base_t_b`` and rotation ``base_R_b`` (scale = the rest scale). For skeletons whose
  rest pose is the bind pose (autorigged ones, static clouds) this is the rest TRS with identity
  rotations;
- a frame's local rotation of joint b is ``base_R_b · exp(ω_b) · exp(δ_b)``: ``ω`` [B, 3] is the
  Phase 1 axis-angle (right-multiplied, i.e. about the joint's own bind-pose axes), ``δ`` [B, 3]
  the Phase 2 correction (zero in Phase 1);
- the root's translation is absolute (``translations[:, 0]`` of the asset clip), the others keep
  their base translation. ω = δ = 0 with the base root translation is exactly the bind pose, so
  the binding frame reproduces the canonical cloud (skinning matrices = identity).

The written clip stores the full local rotation ``base_R · exp(ω) · exp(δ)`` as a quaternion, so
``RiggedPointAsset.pose`` reproduces the fitted positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rigpapr_io.asset import Skeleton
from rigpapr_io.errors import InputError
from rigpapr_io.kinematics import (
    axis_angle_to_matrix,
    forward_kinematics,
    lbs_dense,
    matrix_to_quat,
)

__all__ = ["TorchRig", "rotation_alphas"]


def rotation_alphas(skeleton: Skeleton) -> np.ndarray:
    """[B] α_b = (1 + n_desc(b)) / mean_b(1 + n_desc(b)) (heavier for joints that move more points)."""
    a = 1.0 + skeleton.num_descendants().astype(np.float64)
    return a / a.mean()


@dataclass
class TorchRig:
    """A skeleton on a device. parents: list of B ints; base_t [B, 3]; base_R [B, 3, 3];
    scales [B, 3]; inv_bind [B, 4, 4]; alpha [B] (rotation-regulariser weights)."""

    parents: list
    base_t: torch.Tensor
    base_R: torch.Tensor
    scales: torch.Tensor
    inv_bind: torch.Tensor
    alpha: torch.Tensor

    @property
    def num_joints(self) -> int:
        return len(self.parents)

    @classmethod
    def from_skeleton(cls, skeleton: Skeleton, device=None, dtype=torch.float32) -> "TorchRig":
        bind = np.asarray(skeleton.bind_matrices, dtype=np.float64)
        par = skeleton.parents
        b = skeleton.num_joints
        local = np.empty_like(bind)
        for j in range(b):
            local[j] = bind[j] if par[j] < 0 else np.linalg.inv(bind[par[j]]) @ bind[j]
        s = skeleton.rest_scales.astype(np.float64)
        rs = local[:, :3, :3] / s[:, None, :]
        # nearest rotation (polar decomposition), checked: the base must reproduce the bind pose
        u, _, vt = np.linalg.svd(rs)
        rot = u @ vt
        flip = np.linalg.det(rot) < 0
        if np.any(flip):
            raise InputError(
                f"rig: joint {int(np.flatnonzero(flip)[0])} has a mirrored bind transform; "
                "the fit needs proper rotations"
            )
        err = np.abs(rot * s[:, None, :] - local[:, :3, :3]).max(axis=(1, 2))
        if np.any(err > 1e-4 * max(1.0, float(np.abs(local[:, :3, :3]).max()))):
            j = int(np.argmax(err))
            raise InputError(
                f"rig: the bind transform of joint {j} ('{skeleton.names[j]}') is not reachable by a "
                f"rotation with the joint's rest scale (error {err[j]:.3g}); shear is not supported"
            )
        t = lambda a: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
        return cls(
            [int(p) for p in par],
            t(local[:, :3, 3]),
            t(rot),
            t(s),
            t(np.linalg.inv(bind)),
            t(rotation_alphas(skeleton)),
        )

    # ------------------------------------------------------------------ pose -> matrices
    def local_rotations(
        self, omega: torch.Tensor, delta: torch.Tensor | None = None
    ) -> torch.Tensor:
        """omega: [..., B, 3] (and delta [..., B, 3] or None) -> local rotations [..., B, 3, 3]."""
        self._check(omega, "omega")
        r = self.base_R @ axis_angle_to_matrix(omega)
        if delta is not None:
            self._check(delta, "delta")
            r = r @ axis_angle_to_matrix(delta)
        return r

    def world(
        self, omega: torch.Tensor, root_t: torch.Tensor, delta: torch.Tensor | None = None
    ) -> torch.Tensor:
        """World joint transforms [..., B, 4, 4]. omega: [..., B, 3]; root_t: [..., 3]; delta: [..., B, 3] | None."""
        if root_t.shape[-1] != 3 or root_t.shape[:-1] != omega.shape[:-2]:
            raise ValueError(
                f"root_t: expected shape {list(omega.shape[:-2]) + [3]}, got {list(root_t.shape)}"
            )
        r = self.local_rotations(omega, delta) * self.scales[..., None, :]
        t = self.base_t.expand(omega.shape).clone()
        t[..., 0, :] = root_t
        top = torch.cat([r, t[..., None]], dim=-1)
        bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=top.dtype, device=top.device)
        bottom[..., 0, 3] = 1
        return forward_kinematics(self.parents, torch.cat([top, bottom], dim=-2))

    def skinning(
        self, omega: torch.Tensor, root_t: torch.Tensor, delta: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Skinning matrices A_b = world_b @ inv(bind_b): [..., B, 4, 4]."""
        return self.world(omega, root_t, delta) @ self.inv_bind

    def deform(
        self,
        points: torch.Tensor,
        weights: torch.Tensor,
        omega: torch.Tensor,
        root_t: torch.Tensor,
        delta: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """LBS of canonical points [N, 3] with dense weights [N, B] -> [..., N, 3]."""
        return lbs_dense(points, weights, self.skinning(omega, root_t, delta))

    def quaternions(self, omega: torch.Tensor, delta: torch.Tensor | None = None) -> torch.Tensor:
        """Full local rotations as quaternions wxyz [..., B, 4] (what the asset clip stores)."""
        return matrix_to_quat(self.local_rotations(omega, delta))

    def _check(self, x: torch.Tensor, name: str) -> None:
        if x.dim() < 2 or x.shape[-2:] != (self.num_joints, 3):
            raise ValueError(
                f"{name}: expected shape [..., B={self.num_joints}, 3], got {list(x.shape)}"
            )
