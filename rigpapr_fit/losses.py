"""Photometric losses and image metrics (torch, differentiable, device-agnostic).

Images are ``[..., H, W, C]`` float tensors in ``[0, 1]`` (the project's layout,
docs/conventions.md); ray batches are ``[R, C]``. Every function keeps the input's
device and dtype.

- ``l1``, ``mse``: mean over every element.
- ``ssim``: structural similarity with an 11x11 Gaussian window (sigma 1.5) and the
  usual constants ``C1 = (0.01 L)^2``, ``C2 = (0.03 L)^2`` (Wang et al. 2004),
  ``"valid"`` windows only (no padding), averaged over windows and channels.
- ``psnr``: ``-10 log10(MSE)`` for data range 1 (or ``data_range``).
- LPIPS is **optional**: ``load_lpips()`` returns a callable only when a package
  that ships the complete network weights is importable *and* its weights load
  without a download; otherwise it raises ``LpipsUnavailable`` with the reason.
  Nothing else is ever returned under the LPIPS name.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "l1",
    "mse",
    "psnr",
    "ssim",
    "gaussian_window",
    "LpipsUnavailable",
    "load_lpips",
    "lpips_status",
]


def _check_pair(pred: torch.Tensor, target: torch.Tensor, name: str) -> None:
    if not isinstance(pred, torch.Tensor) or not isinstance(target, torch.Tensor):
        raise TypeError(f"{name}: pred and target must be torch tensors")
    if pred.shape != target.shape:
        raise ValueError(
            f"{name}: pred {tuple(pred.shape)} and target {tuple(target.shape)} must have the same shape"
        )


def l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean absolute error. pred, target: [...] same shape."""
    _check_pair(pred, target, "l1")
    return (pred - target).abs().mean()


def mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error. pred, target: [...] same shape."""
    _check_pair(pred, target, "mse")
    return (pred - target).square().mean()


def psnr(pred: torch.Tensor, target: torch.Tensor, data_range: float = 1.0) -> torch.Tensor:
    """Peak signal-to-noise ratio in dB over all elements. pred, target: [...] same shape."""
    _check_pair(pred, target, "psnr")
    m = (pred.detach() - target.detach()).square().mean().clamp_min(1e-12)
    return 10.0 * torch.log10(torch.as_tensor(data_range, dtype=m.dtype, device=m.device) ** 2 / m)


def gaussian_window(
    size: int = 11, sigma: float = 1.5, *, device=None, dtype=torch.float32
) -> torch.Tensor:
    """Normalized 1-D Gaussian [size] centred on the middle tap."""
    if size < 1 or size % 2 == 0:
        raise ValueError(f"gaussian_window: size must be a positive odd integer, got {size}")
    x = torch.arange(size, device=device, dtype=dtype) - (size - 1) / 2.0
    g = torch.exp(-(x * x) / (2.0 * sigma * sigma))
    return g / g.sum()


def ssim(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    window: int = 11,
    sigma: float = 1.5,
    data_range: float = 1.0,
    reduction: str = "mean",
) -> torch.Tensor:
    """Structural similarity of images.

    pred, target: [H, W, C] or [B, H, W, C] in [0, data_range] (H, W >= ``window``).
    Returns the mean SSIM (scalar) or, with ``reduction="none"``, the per-image mean [B].
    Differentiable in both arguments. The loss form used in training is ``1 - ssim``.
    """
    _check_pair(pred, target, "ssim")
    if pred.dim() not in (3, 4):
        raise ValueError(f"ssim: expected [H, W, C] or [B, H, W, C], got {tuple(pred.shape)}")
    single = pred.dim() == 3
    if single:
        pred, target = pred[None], target[None]
    b, h, w, c = pred.shape
    if h < window or w < window:
        raise ValueError(f"ssim: images of {h}x{w} are smaller than the {window}x{window} window")
    x = pred.permute(0, 3, 1, 2).reshape(b * c, 1, h, w)
    y = target.permute(0, 3, 1, 2).reshape(b * c, 1, h, w)
    g = gaussian_window(window, sigma, device=pred.device, dtype=pred.dtype)
    gx, gy = g.view(1, 1, 1, window), g.view(1, 1, window, 1)

    def blur(z):
        return F.conv2d(F.conv2d(z, gx), gy)

    mu_x, mu_y = blur(x), blur(y)
    sxx = blur(x * x) - mu_x * mu_x
    syy = blur(y * y) - mu_y * mu_y
    sxy = blur(x * y) - mu_x * mu_y
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    smap = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / (
        (mu_x * mu_x + mu_y * mu_y + c1) * (sxx + syy + c2)
    )
    per_image = smap.reshape(b, c, -1).mean(dim=(1, 2))
    if reduction == "none":
        return per_image
    if reduction != "mean":
        raise ValueError(f"ssim: reduction must be 'mean' or 'none', got {reduction!r}")
    return per_image.mean()


# ----------------------------------------------------------------------------- LPIPS (optional)
class LpipsUnavailable(RuntimeError):
    """No LPIPS with complete, locally available weights can be built on this machine."""


def load_lpips(net: str = "vgg", device=None):
    """An LPIPS(net) callable ``f(pred [B,H,W,3], target [B,H,W,3]) -> [B]`` in [0, 1] images.

    Uses the ``lpips`` package only if both its linear layers and the torchvision backbone
    weights load from the local caches (no download is attempted: the hub is set offline).
    Raises ``LpipsUnavailable`` with the reason otherwise. Never substitutes another metric.
    """
    try:
        import lpips  # type: ignore
    except Exception as exc:  # noqa: BLE001 - report the original error
        raise LpipsUnavailable(
            f"the 'lpips' package is not importable ({type(exc).__name__}: {exc})"
        ) from exc
    import os

    old = os.environ.get("HF_HUB_OFFLINE")
    try:
        os.environ["HF_HUB_OFFLINE"] = "1"
        # torchvision downloads backbone weights on demand; refuse when they are not cached.
        hub = torch.hub.get_dir()
        ckpt = os.path.join(hub, "checkpoints")
        wanted = {"vgg": "vgg16-", "alex": "alexnet-", "squeeze": "squeezenet1_1-"}.get(net)
        if wanted is None:
            raise LpipsUnavailable(f"unknown LPIPS backbone {net!r}")
        if not (os.path.isdir(ckpt) and any(f.startswith(wanted) for f in os.listdir(ckpt))):
            raise LpipsUnavailable(
                f"the {net} backbone weights are not in the local torch hub cache ({ckpt}); "
                "LPIPS needs them and nothing is downloaded"
            )
        model = lpips.LPIPS(net=net, verbose=False)
    except LpipsUnavailable:
        raise
    except Exception as exc:  # noqa: BLE001
        raise LpipsUnavailable(
            f"lpips.LPIPS(net={net!r}) could not be built ({type(exc).__name__}: {exc})"
        ) from exc
    finally:
        if old is None:
            os.environ.pop("HF_HUB_OFFLINE", None)
        else:
            os.environ["HF_HUB_OFFLINE"] = old
    model = model.eval()
    if device is not None:
        model = model.to(device)
    for p in model.parameters():
        p.requires_grad_(False)

    def fn(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        _check_pair(pred, target, "lpips")
        if pred.dim() == 3:
            pred, target = pred[None], target[None]
        x = pred.permute(0, 3, 1, 2) * 2 - 1
        y = target.permute(0, 3, 1, 2) * 2 - 1
        return model.to(x.device)(x, y).reshape(-1)

    return fn


def lpips_status(net: str = "vgg") -> str:
    """'available' or the reason LPIPS is absent (for provenance and logs)."""
    try:
        load_lpips(net)
    except LpipsUnavailable as exc:
        return f"absent: {exc}"
    return "available"
