"""Attention-guided track seeding."""

from typing import NamedTuple

import numpy as np
import pytest
import torch

from rigpapr_fit.priors.seeding import seed_queries_from_attention
from rigpapr_io.errors import InputError


class FakeResult(
    NamedTuple
):  # the RenderResult fields seeding reads (a plain container, not a mock of logic)
    indices: torch.Tensor
    weights: torch.Tensor


def brute_force_seed(indices, weights, mask, width, threshold):
    """Loop twin: per pixel the top-1 point, then per point the best pixel."""
    best = {}
    for r in range(indices.shape[0]):
        if not mask[r]:
            continue
        cand = [
            (weights[r, k], indices[r, k]) for k in range(indices.shape[1]) if indices[r, k] >= 0
        ]
        if not cand:
            continue
        w = max(c[0] for c in cand)
        i = [c[1] for c in cand if c[0] == w][0]
        if w < threshold:
            continue
        if i not in best or w > best[i][0] or (w == best[i][0] and r < best[i][1]):
            best[i] = (w, r)
    out = sorted((r, i, w) for i, (w, r) in best.items())
    return [(r % width + 0.5, r // width + 0.5, i, w) for r, i, w in out]


def test_hand_built_picks_top1_dedups_and_thresholds():
    w, h = 3, 2
    # pixel 0: point 7 (0.5) over point 2 (0.3); pixel 1: point 7 at 0.9 (better pixel for 7)
    # pixel 2: point 4 at 0.04 (below threshold); pixel 3: empty; pixel 4: point 2 at 0.2 (masked out)
    # pixel 5: point 2 at 0.06
    idx = torch.tensor([[2, 7], [7, -1], [4, 1], [-1, -1], [2, 3], [2, 5]])
    wts = torch.tensor([[0.3, 0.5], [0.9, 0.0], [0.04, 0.01], [0.0, 0.0], [0.2, 0.1], [0.06, 0.05]])
    mask = np.array([[1, 1, 1], [1, 0, 1]], bool)
    s = seed_queries_from_attention(FakeResult(idx, wts), mask, w, h, threshold=0.05, frame=3)
    assert s.point_ids.tolist() == [7, 2]
    np.testing.assert_allclose(s.queries, [[3, 1.5, 0.5], [3, 2.5, 1.5]])
    np.testing.assert_allclose(s.weights, [0.9, 0.06], rtol=1e-6)
    assert s.pixels.tolist() == [1, 5]


def test_random_matches_brute_force_twin():
    rng = np.random.default_rng(0)
    w, h, k = 13, 9, 5
    idx = rng.integers(-1, 40, (w * h, k))
    wts = np.where(idx >= 0, rng.random((w * h, k)) * 0.3, 0.0).astype(np.float32)
    mask = rng.random(w * h) > 0.3
    s = seed_queries_from_attention(
        FakeResult(torch.as_tensor(idx), torch.as_tensor(wts)), mask, w, h, 0.05
    )
    ref = brute_force_seed(idx, wts, mask, w, 0.05)
    assert len(s) == len(ref) > 5
    for (u, v, i, wt), q, pid in zip(ref, s.queries, s.point_ids):
        assert (q[1], q[2], pid) == (u, v, i)
    assert len(set(s.point_ids.tolist())) == len(s)


def test_partial_render_with_pixels():
    idx = torch.tensor([[5], [6]])
    wts = torch.tensor([[0.5], [0.7]])
    s = seed_queries_from_attention(
        FakeResult(idx, wts), np.ones((4, 4), bool), 4, 4, pixels=np.array([[2.5, 1.5], [0.5, 3.5]])
    )
    np.testing.assert_allclose(s.queries[:, 1:], [[2.5, 1.5], [0.5, 3.5]])
    assert s.point_ids.tolist() == [5, 6]


def test_bad_inputs():
    idx, wts = torch.zeros((6, 2), dtype=torch.int64), torch.zeros((6, 2))
    with pytest.raises(InputError, match="mask"):
        seed_queries_from_attention(FakeResult(idx, wts), np.ones((3, 3), bool), 3, 2)
    with pytest.raises(InputError, match="rays"):
        seed_queries_from_attention(FakeResult(idx, wts), np.ones(4, bool), 2, 2)
    with pytest.raises(InputError, match="same shape"):
        seed_queries_from_attention(FakeResult(idx, wts[:, :1]), np.ones(6, bool), 3, 2)


def test_real_render_seeds_are_top1_attended_points():
    from rigpapr_io.camera import Camera
    from rigpapr_io.render.renderer import PAPRRenderer
    from rigpapr_io.render.settings import RendererSettings

    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    n = 400
    pts = torch.as_tensor(rng.normal(size=(n, 3)) * 0.4, dtype=torch.float32)
    from dataclasses import replace

    s = replace(RendererSettings.preset("cpu"), bkg_logit=-2.0)  # points take most of the weight
    r = PAPRRenderer(s)
    feats = torch.randn(n, s.feature_dim)
    infl = torch.as_tensor(rng.random(n) * 2.0, dtype=torch.float32)
    cam = Camera.from_fov(Camera.look_at([0, 0, 4.0], [0, 0, 0]), 24, 20, 0.7)
    with torch.no_grad():
        res = r.render_camera(pts, feats, infl, cam)
    mask = (res.alpha > 0.05).numpy()
    seeds = seed_queries_from_attention(res, mask, 24, 20, threshold=0.05)
    ref = brute_force_seed(res.indices.numpy(), res.weights.numpy(), mask, 24, 0.05)
    assert len(seeds) == len(ref) > 10
    assert seeds.point_ids.tolist() == [i for _, _, i, _ in ref]
    # every seeded point is among its own pixel's selected points, with the stored weight
    for q, pid, wt in zip(seeds.queries, seeds.point_ids, seeds.weights):
        row = int(q[2] - 0.5) * 24 + int(q[1] - 0.5)
        k = res.indices[row].tolist().index(pid)
        assert abs(float(res.weights[row, k]) - wt) < 1e-6
