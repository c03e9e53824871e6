"""Top-K selection: the accelerated (numba, binned) path against the brute-force oracle,
and the oracle against the definition evaluated independently in numpy."""

import math

import numpy as np
import pytest
import torch

from rigpapr_io.camera import Camera
from rigpapr_io.errors import InputError
from rigpapr_io.render import select_topk, select_topk_bruteforce, select_topk_numba


def assert_same_selection(a, b, rtol=1e-9):
    """Identical sorted index lists, except where a swap is explained by an exact distance tie
    (within rounding) at the K-th boundary."""
    ia, ib = a.indices.numpy(), b.indices.numpy()
    da, db = a.distances.numpy(), b.distances.numpy()
    assert ia.shape == ib.shape
    np.testing.assert_array_equal(ia >= 0, ib >= 0)  # same number of eligible points per ray
    np.testing.assert_allclose(da, db, rtol=rtol, atol=0)
    bad = [j for j in range(len(ia)) if set(ia[j]) != set(ib[j])]
    for j in bad:  # only near-ties may differ
        kth = da[j][ia[j] >= 0].max()
        diff = set(ia[j]) ^ set(ib[j])
        dd = {int(i): d for i, d in zip(np.r_[ia[j], ib[j]], np.r_[da[j], db[j]])}
        assert all(abs(dd[i] - kth) <= rtol * kth for i in diff), f"ray {j}: {sorted(diff)}"
    assert len(bad) <= max(1, len(ia) // 1000)


def numpy_definition(P, o, d, k, r):
    """The definition, in numpy float64, one ray at a time."""
    out = []
    for j in range(len(d)):
        dj = d[j] / np.linalg.norm(d[j])
        v = P - o[j]
        s = v @ dj
        t = v - s[:, None] * dj
        dist = np.sqrt((t * t).sum(1))
        ok = (s > 0) & (dist <= (np.inf if r is None else r))
        cand = np.nonzero(ok)[0]
        order = cand[np.lexsort((cand, dist[cand]))][:k]
        out.append(list(order) + [-1] * (k - len(order)))
    return np.array(out)


def scene(seed, n=3000):
    """A cloud around the origin with a cluster of points on one ray, points behind the camera and
    points outside the image."""
    g = torch.Generator().manual_seed(seed)
    P = torch.randn(n, 3, generator=g, dtype=torch.float64)
    cam = Camera.from_fov(Camera.look_at([0.3, 0.5, 4.0], [0, 0, 0]), 48, 40, 0.7)
    o, d = cam.rays(dtype=torch.float64)
    ray = d[777]
    cluster = (
        o[0]
        + ray * torch.linspace(1.0, 6.0, 60, dtype=torch.float64)[:, None]
        + 1e-3 * torch.randn(60, 3, generator=g, dtype=torch.float64)
    )
    behind = o[0] - d[:100] * 2.0  # mirrored behind the camera (on the rays' lines, s < 0)
    outside = torch.randn(200, 3, generator=g, dtype=torch.float64) * 3 + torch.tensor(
        [8.0, 0, 0], dtype=torch.float64
    )
    P = torch.cat([P, cluster, behind, outside])
    return P, o, d, cam


@pytest.mark.parametrize("r", [0.05, 0.3, None])
def test_numba_equals_bruteforce_camera(r):
    P, o, d, _ = scene(0)
    a = select_topk_numba(P, o, d, 20, r)
    b = select_topk_bruteforce(P, o, d, 20, r)
    assert_same_selection(a, b)
    # the cluster on one ray is found, and nothing behind the camera ever is
    assert (a.indices[777] >= 3000).sum() >= 15
    behind = set(range(3060, 3160))
    assert not behind & set(a.indices.flatten().tolist())
    if r == 0.05:
        assert (a.indices < 0).any()  # some rays see fewer than K points within the cut-off


def test_bruteforce_matches_numpy_definition():
    P, o, d, _ = scene(1, n=400)
    sub = torch.arange(0, len(d), 37)
    for r in (0.2, None):
        b = select_topk_bruteforce(P, o[sub], d[sub], 8, r)
        ref = numpy_definition(P.numpy(), o[sub].numpy(), d[sub].numpy(), 8, r)
        np.testing.assert_array_equal(b.indices.numpy(), ref)


def test_rays_in_all_directions_and_points_near_origin():
    g = torch.Generator().manual_seed(3)
    P = torch.randn(2000, 3, generator=g, dtype=torch.float64) * 2
    P[:5] = 0.01 * torch.randn(5, 3, generator=g, dtype=torch.float64)  # within r of the origin
    d = torch.randn(3000, 3, generator=g, dtype=torch.float64)  # a full sphere of directions
    o = torch.zeros(3000, 3, dtype=torch.float64)
    for r in (0.1, 0.5, None):
        assert_same_selection(
            select_topk_numba(P, o, d, 12, r), select_topk_bruteforce(P, o, d, 12, r)
        )


def test_several_and_many_origins():
    g = torch.Generator().manual_seed(4)
    P = torch.rand(1500, 3, generator=g, dtype=torch.float64) * 2 - 1
    d = torch.randn(600, 3, generator=g, dtype=torch.float64)
    few = torch.randn(3, 3, generator=g, dtype=torch.float64) * 3
    o_few = few[torch.arange(600) % 3]
    o_many = torch.randn(600, 3, generator=g, dtype=torch.float64) * 3  # every ray its own origin
    for o in (o_few, o_many):
        for r in (0.15, None):
            assert_same_selection(
                select_topk_numba(P, o, d, 10, r), select_topk_bruteforce(P, o, d, 10, r)
            )


def test_fewer_points_than_k_and_float32_inputs():
    P = torch.tensor([[0.0, 0.0, -2.0], [0.1, 0.0, -3.0], [0.0, 0.0, 2.0]])
    o = torch.zeros(2, 3)
    d = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    a = select_topk(P, o, d, 4, None)
    assert a.indices.tolist() == [[0, 1, -1, -1], [2, -1, -1, -1]]
    assert a.distances.dtype == torch.float32
    assert math.isclose(a.distances[0, 1].item(), 0.1, rel_tol=1e-6) and math.isinf(
        a.distances[0, 2].item()
    )
    b = select_topk_bruteforce(P, o, d, 4, None)
    assert b.indices.tolist() == a.indices.tolist()


def test_bad_inputs():
    P, o, d = torch.zeros(5, 3), torch.zeros(4, 3), torch.ones(4, 3)
    with pytest.raises(InputError, match="points"):
        select_topk(torch.zeros(5, 2), o, d, 3)
    with pytest.raises(InputError, match="origins/dirs"):
        select_topk(P, o, torch.ones(3, 3), 3)
    with pytest.raises(InputError, match="k:"):
        select_topk(P, o, d, 0)
    with pytest.raises(InputError, match="dirs"):
        select_topk(P, o, torch.zeros(4, 3), 3)
    with pytest.raises(InputError, match="method"):
        select_topk(P, o, d, 3, method="fast")
