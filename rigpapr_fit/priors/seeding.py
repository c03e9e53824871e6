"""Attention-guided track seeding (RigPAPR): tracking queries tied to the cloud's points.

Render the binding frame; for every foreground pixel take the point with the highest attention
weight (top-1) if that weight is at least ``threshold`` (0.05 in the paper); a point attended
by several pixels is kept once, at the pixel where its weight is highest. The query of a kept
point is that pixel's centre ``(frame, u + 0.5, v + 0.5)`` (docs/conventions.md), so every
track the tracker returns is the image trajectory of one known cloud point.

The attention weights are the renderer's ``RenderResult.weights [R, K]`` as it returns them
(the softmax weights of the K point slots; the background slot is not among them), with
``indices [R, K]`` (-1 for empty slots, whose weights are ignored).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigpapr_io.errors import InputError

__all__ = ["SeedResult", "seed_queries_from_attention"]


@dataclass
class SeedResult:
    """Tracking queries tied to cloud points.

    queries: [M, 3] float32 ``(frame, x, y)`` in pixel coordinates (pixel centres at +0.5);
    point_ids: [M] int64 index of the cloud point each query follows;
    weights: [M] float32 the attention weight of that point at its query pixel;
    pixels: [M] int64 flat pixel index ``v * width + u`` of each query.
    Ordered by increasing flat pixel index (row-major), so the result is deterministic."""

    queries: np.ndarray
    point_ids: np.ndarray
    weights: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return len(self.point_ids)


def _to_numpy(x, name: str) -> np.ndarray:
    if x is None:
        raise InputError(f"seed_queries_from_attention: RenderResult.{name} is missing")
    if hasattr(x, "detach"):  # a torch tensor on any device
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def seed_queries_from_attention(
    result, mask, width: int, height: int, threshold: float = 0.05, frame: int = 0, pixels=None
) -> SeedResult:
    """Queries for the tracker from the renderer's attention at the binding frame.

    result: a RenderResult with ``indices [R, K]`` (int, -1 = empty) and ``weights [R, K]``;
    mask: [H*W] or [H, W] bool foreground mask of the frame (True = subject);
    width, height: image size; R must equal ``width * height`` (a full, row-major render)
        unless ``pixels`` is given;
    pixels: optional [R, 2] pixel-centre coordinates (u + 0.5, v + 0.5) of the rendered rays
        (a render of a subset of the pixels, e.g. only the foreground);
    threshold: minimum attention weight of the top-1 point; frame: the query frame.
    """
    width, height = int(width), int(height)
    if width <= 0 or height <= 0:
        raise InputError(
            f"seed_queries_from_attention: width/height must be positive, got {width}x{height}"
        )
    if not (np.isfinite(threshold) and 0.0 <= threshold <= 1.0):
        raise InputError(
            f"seed_queries_from_attention: threshold must lie in [0, 1], got {threshold}"
        )
    idx = _to_numpy(getattr(result, "indices", None), "indices")
    w = _to_numpy(getattr(result, "weights", None), "weights")
    if idx.ndim != 2 or w.shape != idx.shape:
        raise InputError(
            f"seed_queries_from_attention: expected indices and weights of the same shape [R, K], "
            f"got {list(idx.shape)} and {list(w.shape)}"
        )
    r = idx.shape[0]
    m = _to_numpy(mask, "mask").astype(bool)
    if m.shape not in ((height, width), (height * width,)):
        raise InputError(
            f"seed_queries_from_attention: mask must be [H={height}, W={width}] or [H*W={height * width}], "
            f"got {list(m.shape)}"
        )
    m = m.reshape(-1)
    if pixels is None:
        if r != width * height:
            raise InputError(
                f"seed_queries_from_attention: {r} rays but the image has {width}x{height} = "
                f"{width * height} pixels; pass pixels=[R, 2] for a partial render"
            )
        flat = np.arange(r, dtype=np.int64)
    else:
        px = _to_numpy(pixels, "pixels").astype(np.float64)
        if px.shape != (r, 2):
            raise InputError(
                f"seed_queries_from_attention: pixels must be [R={r}, 2], got {list(px.shape)}"
            )
        u = np.floor(px[:, 0]).astype(np.int64)
        v = np.floor(px[:, 1]).astype(np.int64)
        if (
            u.min(initial=0) < 0
            or v.min(initial=0) < 0
            or u.max(initial=0) >= width
            or v.max(initial=0) >= height
        ):
            raise InputError("seed_queries_from_attention: pixels outside the image")
        flat = v * width + u
    if idx.shape[1] == 0 or r == 0:
        return _empty()
    w = np.where(idx >= 0, w.astype(np.float64), -np.inf)
    best = np.argmax(w, axis=1)
    rows = np.arange(r)
    top_w = w[rows, best]
    top_i = idx[rows, best].astype(np.int64)
    keep = m[flat] & (top_i >= 0) & (top_w >= threshold)
    if not np.any(keep):
        return _empty()
    top_w, top_i, flat = top_w[keep], top_i[keep], flat[keep]
    # deduplicate points: keep the pixel where the point's weight is highest (ties: lowest pixel index)
    order = np.lexsort((flat, -top_w, top_i))  # by point, then weight descending, then pixel
    first = np.ones(len(order), dtype=bool)
    first[1:] = top_i[order][1:] != top_i[order][:-1]
    sel = order[first]
    sel = sel[np.argsort(flat[sel], kind="stable")]
    fl = flat[sel]
    queries = np.stack(
        [np.full(len(sel), float(frame)), (fl % width) + 0.5, (fl // width) + 0.5], axis=1
    )
    return SeedResult(queries.astype(np.float32), top_i[sel], top_w[sel].astype(np.float32), fl)


def _empty() -> SeedResult:
    return SeedResult(
        np.zeros((0, 3), np.float32),
        np.zeros(0, np.int64),
        np.zeros(0, np.float32),
        np.zeros(0, np.int64),
    )
