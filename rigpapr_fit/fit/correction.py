"""The temporal correction MLP of Phase 2.

Input: the time ``x = t / T`` encoded as ``PE_L(x) = [x, sin(2^0 x), cos(2^0 x), ..., sin(2^(L-1) x),
cos(2^(L-1) x)]`` (L = 11: 23 dims, the renderer's positional-encoding layout); two hidden layers of
``hidden`` units with ReLU; a zero-initialised linear head emitting 3B axis-angle corrections δ.
The corrections are taken relative to the binding frame (``δ(t) − δ(t_bind)``) so the binding
frame stays exactly the bind pose.
"""

from __future__ import annotations

import torch
from torch import nn

from rigpapr_io.render.nets import positional_encoding


class CorrectionMLP(nn.Module):
    """times [T] (t / T in [0, 1)) -> corrections [T, B, 3]."""

    def __init__(self, num_joints: int, frequencies: int = 11, hidden: int = 128):
        super().__init__()
        self.num_joints = int(num_joints)
        self.frequencies = int(frequencies)
        self.body = nn.Sequential(
            nn.Linear(2 * self.frequencies + 1, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
        )
        self.head = nn.Linear(hidden, 3 * self.num_joints)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def encode(self, times: torch.Tensor) -> torch.Tensor:
        """times [T] -> [T, 2L + 1]."""
        if times.dim() != 1:
            raise ValueError(f"times: expected shape [T], got {list(times.shape)}")
        return positional_encoding(times[:, None], self.frequencies)

    def forward(self, times: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(self.encode(times))).reshape(times.shape[0], self.num_joints, 3)


def build_correction_mlp(
    num_joints: int, frequencies: int, hidden: int, seed: int, device
) -> CorrectionMLP:
    """A CorrectionMLP whose initial weights depend only on ``seed`` (built on the CPU, then moved)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        m = CorrectionMLP(num_joints, frequencies, hidden)
    return m.to(device)
