"""The networks of the PAPR renderer: positional encoding, the official LayerNorm, MLPs.

Pure functions plus three small modules; no selection, no rays. Layouts follow the
published method (Zhang et al., PAPR, NeurIPS 2023, and its public reference code) so an official checkpoint maps
onto them one tensor to one tensor (``official.py``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .settings import RendererSettings


def positional_encoding(x: torch.Tensor, L: int) -> torch.Tensor:
    """``PE_L`` per coordinate, no pi factor.

    x: [..., C]. Returns [..., C * (2L + 1)] laid out coordinate by coordinate as
    ``[x_c, sin(2^0 x_c), cos(2^0 x_c), ..., sin(2^(L-1) x_c), cos(2^(L-1) x_c)]`` (the
    official layout, so that imported weights line up).
    """
    if L == 0:
        return x
    freqs = torch.pow(2.0, torch.arange(L, device=x.device, dtype=x.dtype))  # exact powers of two
    xf = x[..., None] * freqs  # [..., C, L]
    sc = torch.stack([torch.sin(xf), torch.cos(xf)], dim=-1).flatten(-2)  # [..., C, 2L]
    return torch.cat([x[..., None], sc], dim=-1).flatten(-2)


def activation(x: torch.Tensor, kind: str) -> torch.Tensor:
    """``"relu"``, ``"leaky_relu"`` (negative slope 0.2) or ``"none"``."""
    if kind == "relu":
        return F.relu(x)
    if kind == "leaky_relu":
        return F.leaky_relu(x, 0.2)
    if kind == "none":
        return x
    raise ValueError(f"unknown activation {kind!r}")


class _LayerNormFn(torch.autograd.Function):
    """The official layer norm with its gradient in closed form.

    With ``c = x - mean(x)``, ``std = |c| / sqrt(n - 1)``, ``s = std + eps`` and ``xh = c / s``,
    ``y = w * xh + b`` has ``dL/dx = (g' - mean(g')) / s - xh * sum(g' * xh) / ((n - 1) * std)`` where
    ``g' = w * dL/dy`` (``mean(xh) = 0``; the second term is 0 for a constant row, where std = 0).
    Autograd's version of the same formula spent most of a fit step's division and masking time in the
    backward of ``c / (std + eps)`` and of the vector norm; this one costs a handful of row-wise passes.
    """

    @staticmethod
    def forward(ctx, x, weight, bias, eps):
        n = x.shape[-1]
        c = x - x.mean(-1, keepdim=True)
        std = torch.linalg.vector_norm(c, dim=-1, keepdim=True) / math.sqrt(max(n - 1, 1))
        inv = (std + eps).reciprocal()
        xh = c * inv
        ctx.save_for_backward(xh, inv, std, weight)
        return torch.addcmul(bias, xh, weight)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g):
        xh, inv, std, weight = ctx.saved_tensors
        n = xh.shape[-1]
        gx = gw = gb = None
        if ctx.needs_input_grad[0]:
            gp = g * weight
            k = torch.where(
                std > 0,
                (gp * xh).sum(-1, keepdim=True) / (std * max(n - 1, 1)),
                torch.zeros_like(std),
            )
            gx = (gp - gp.mean(-1, keepdim=True)) * inv - xh * k
        lead = tuple(range(g.dim() - 1))
        if ctx.needs_input_grad[1]:
            gw = (g * xh).sum(lead)
        if ctx.needs_input_grad[2]:
            gb = g.sum(lead)
        return gx, gw, gb, None


class _LinearFn(torch.autograd.Function):
    """``x @ weight.T + bias`` whose input gradient is computed against the weight zero-padded to a multiple of
    8 input columns, then sliced: on CPU (MKL, float32) ``[M, 64] @ [64, 117]`` took 6.9 ms and ``@ [64, 120]``
    3.1 ms, so the first layer of the key and value MLPs (117 and 110 inputs) paid twice for its backward.
    The padded columns are zeros, so the gradient is the same product."""

    @staticmethod
    def forward(ctx, x, weight, bias):
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        return F.linear(x, weight, bias)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g):
        x, weight = ctx.saved_tensors
        gx = gw = gb = None
        if ctx.needs_input_grad[0]:
            k = weight.shape[1]
            pad = -k % 8
            gx = (g @ F.pad(weight, (0, pad)))[..., :k] if pad else g @ weight
        if ctx.needs_input_grad[1]:
            gw = g.reshape(-1, g.shape[-1]).T @ x.reshape(-1, x.shape[-1])
        if ctx.has_bias and ctx.needs_input_grad[2]:
            gb = g.reshape(-1, g.shape[-1]).sum(0)
        return gx, gw, gb


class OfficialLayerNorm(nn.Module):
    """PAPR's LayerNorm: ``weight * (x - mean) / (std + eps) + bias`` with the *unbiased* std
    (differs from ``torch.nn.LayerNorm``, which uses the biased variance inside the sqrt)."""

    def __init__(self, features: int, eps: float):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(features))
        self.bias = nn.Parameter(torch.zeros(features))
        self.eps = float(eps)

    def forward(self, x):  # [..., F]
        # The same formula, with the unbiased std computed as |x - mean| / sqrt(n - 1) (torch's std over a short
        # last dimension ran ~25x slower than mean + sub + vector_norm together) and the gradient in closed form
        # (_LayerNormFn: a fit-sized render step's forward + backward 136 -> 120 ms against autograd's backward).
        return _LayerNormFn.apply(x, self.weight, self.bias, self.eps)

    def reference(self, x):
        """The official formula with torch's std, term by term (``forward`` is tested against it)."""
        mean = x.mean(-1, keepdim=True)
        std = x.std(-1, keepdim=True)
        return self.weight * (x - mean) / (std + self.eps) + self.bias


class MLP(nn.Module):
    """``depth`` linear layers, ``act`` between them, none after the last.

    ``skip``: 0-based index of the layer whose input is ``cat([h, x])`` (hidden first, then the
    MLP input, as the official code concatenates). ``layernorm``: official LayerNorm on the
    input and on the output.
    """

    def __init__(
        self,
        in_dim: int,
        width: int,
        out_dim: int,
        depth: int,
        act: str,
        skip: int | None = None,
        layernorm: bool = False,
        eps: float = 1e-6,
    ):
        super().__init__()
        self.act = act
        self.skip = skip
        dims_in = [in_dim if i == 0 else width for i in range(depth)]
        if skip is not None:
            dims_in[skip] += in_dim
        dims_out = [out_dim if i == depth - 1 else width for i in range(depth)]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims_in, dims_out))
        self.in_norm = OfficialLayerNorm(in_dim, eps) if layernorm else None
        self.out_norm = OfficialLayerNorm(out_dim, eps) if layernorm else None

    def forward(self, x):  # [..., in_dim] -> [..., out_dim]
        if self.in_norm is not None:
            x = self.in_norm(x)
        h = x
        last = len(self.layers) - 1
        for i, lin in enumerate(self.layers):
            if i == self.skip:
                h = torch.cat([h, x], dim=-1)
            h = _LinearFn.apply(h, lin.weight, lin.bias) if lin.in_features % 8 else lin(h)
            if i < last:
                h = activation(h, self.act)
        if self.out_norm is not None:
            h = self.out_norm(h)
        return h

    def matmul_flops(self) -> int:
        """Multiply-adds per input row of the linear layers (x2 = FLOPs)."""
        return sum(lin.in_features * lin.out_features for lin in self.layers)


class PAPRNetworks(nn.Module):
    """Key, query and value MLPs plus the attention projections ``w_k``, ``w_q``.

    Parameter names (``key.layers.0.weight``, ``w_k.bias``, ...) are the names stored in an
    asset's renderer state.
    """

    def __init__(self, s: RendererSettings):
        super().__init__()
        self.key = MLP(
            s.key_in_dim,
            s.kq_width,
            s.kq_out,
            s.kq_depth,
            s.activation,
            None,
            s.kq_layernorm,
            s.eps,
        )
        self.query = MLP(
            s.query_in_dim,
            s.kq_width,
            s.kq_out,
            s.kq_depth,
            s.activation,
            None,
            s.kq_layernorm,
            s.eps,
        )
        self.value = MLP(
            s.value_in_dim,
            s.value_width,
            3,
            s.value_depth,
            s.activation,
            s.value_skip,
            False,
            s.eps,
        )
        self.w_k = nn.Linear(s.kq_out, s.attn_dim)
        self.w_q = nn.Linear(s.kq_out, s.attn_dim)
        nn.init.xavier_uniform_(self.w_k.weight)
        nn.init.xavier_uniform_(self.w_q.weight)
        self.attn_scale = 1.0 / math.sqrt(s.attn_dim)

    def flops_per_pair(self) -> tuple[int, int]:
        """(multiply-adds per (ray, point) pair, multiply-adds per ray) of the linear layers."""
        per_pair = (
            self.key.matmul_flops()
            + self.w_k.in_features * self.w_k.out_features
            + self.value.matmul_flops()
            + self.w_k.out_features
        )
        per_ray = self.query.matmul_flops() + self.w_q.in_features * self.w_q.out_features
        return per_pair, per_ray
