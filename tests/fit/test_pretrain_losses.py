"""Losses and metrics against independent float64 numpy computations."""

import math

import numpy as np
import pytest
import torch

from rigpapr_fit import losses


def _ssim_numpy(x, y, win=11, sigma=1.5, L=1.0):
    """Independent twin: explicit 2-D Gaussian window, loop over every valid window position."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    r = np.arange(win) - (win - 1) / 2
    g1 = np.exp(-(r**2) / (2 * sigma**2))
    w = np.outer(g1, g1)
    w /= w.sum()
    c1, c2 = (0.01 * L) ** 2, (0.03 * L) ** 2
    h, wd, c = x.shape
    vals = []
    for ch in range(c):
        for i in range(h - win + 1):
            for j in range(wd - win + 1):
                a = x[i : i + win, j : j + win, ch]
                b = y[i : i + win, j : j + win, ch]
                ma, mb = (w * a).sum(), (w * b).sum()
                va = (w * a * a).sum() - ma * ma
                vb = (w * b * b).sum() - mb * mb
                cov = (w * a * b).sum() - ma * mb
                vals.append(
                    ((2 * ma * mb + c1) * (2 * cov + c2)) / ((ma**2 + mb**2 + c1) * (va + vb + c2))
                )
    return float(np.mean(vals))


def test_ssim_matches_bruteforce_twin():
    rng = np.random.default_rng(0)
    x = rng.random((16, 14, 3))
    y = np.clip(x + 0.1 * rng.standard_normal(x.shape), 0, 1)
    got = float(losses.ssim(torch.tensor(x), torch.tensor(y)))
    want = _ssim_numpy(x, y)
    assert abs(got - want) < 1e-10
    # float32 path agrees too, and batched reduction="none" gives per-image values
    b = losses.ssim(
        torch.tensor(np.stack([x, x]), dtype=torch.float32),
        torch.tensor(np.stack([y, x]), dtype=torch.float32),
        reduction="none",
    )
    assert b.shape == (2,)
    assert abs(float(b[0]) - want) < 1e-5 and abs(float(b[1]) - 1.0) < 1e-6


def test_ssim_identity_and_ordering():
    rng = np.random.default_rng(1)
    x = torch.tensor(rng.random((20, 20, 3)))
    assert float(losses.ssim(x, x)) == pytest.approx(1.0, abs=1e-12)
    small = losses.ssim(x, (x + 0.02 * torch.randn_like(x)).clamp(0, 1))
    large = losses.ssim(x, (x + 0.2 * torch.randn_like(x)).clamp(0, 1))
    assert 1.0 > float(small) > float(large)


def test_ssim_gradcheck():
    rng = np.random.default_rng(2)
    x = torch.tensor(rng.random((11, 11, 1)), requires_grad=True)
    y = torch.tensor(rng.random((11, 11, 1)))
    assert torch.autograd.gradcheck(
        lambda a: losses.ssim(a, y), (x,), eps=1e-6, atol=1e-6, fast_mode=True
    )


def test_psnr_mse_l1_values():
    a = torch.zeros(4, 5, 3)
    b = torch.full((4, 5, 3), 0.1)
    assert float(losses.mse(a, b)) == pytest.approx(0.01, rel=1e-6)
    assert float(losses.l1(a, b)) == pytest.approx(0.1, rel=1e-6)
    assert float(losses.psnr(a, b)) == pytest.approx(20.0, abs=1e-4)
    rng = np.random.default_rng(3)
    x, y = rng.random((7, 3)), rng.random((7, 3))
    want = -10 * math.log10(((x - y) ** 2).mean())
    assert float(losses.psnr(torch.tensor(x), torch.tensor(y))) == pytest.approx(want, abs=1e-9)


def test_loss_shape_errors():
    with pytest.raises(ValueError, match="same shape"):
        losses.mse(torch.zeros(3, 3), torch.zeros(3, 2))
    with pytest.raises(ValueError, match="smaller than the 11x11 window"):
        losses.ssim(torch.zeros(8, 8, 3), torch.zeros(8, 8, 3))
    with pytest.raises(ValueError, match=r"\[H, W, C\]"):
        losses.ssim(torch.zeros(12, 12), torch.zeros(12, 12))


def test_lpips_is_optional_and_never_substituted():
    try:
        import lpips  # noqa: F401

        has = True
    except ImportError:
        has = False
    if has:
        pytest.skip("lpips is installed here; the unavailable path is not testable")
    with pytest.raises(losses.LpipsUnavailable, match="lpips"):
        losses.load_lpips()
    assert losses.lpips_status().startswith("absent:")
