"""Perceptual image distance: LPIPS where its weights are on this machine, else ST-LPIPS.

Two learned metrics share one architecture here (AlexNet features at five depths, each unit-
normalised over channels, squared differences weighted per channel by a learned 1x1 layer,
averaged over the image, summed over the depths; inputs in [-1, 1], shifted and scaled per
channel first):

- **LPIPS** (Zhang et al. 2018, v0.1, AlexNet): the standard metric. No package ships its
  weights offline, so it is used only where both files are present in ``LPIPS_DIR``
  (default ``~/.cache/rigpapr/lpips``, or the ``RIGPAPR_LPIPS_DIR`` environment variable):
  ``alex.pth`` (the linear layers of the ``lpips`` package, ``weights/v0.1/alex.pth``) and
  ``alexnet-owt-7be5be79.pth`` (torchvision's ImageNet AlexNet).
- **ST-LPIPS** (Ghildyal & Liu 2022, shift-tolerant LPIPS, AlexNet variant): the same idea
  with a network made tolerant to small shifts (the first convolution at stride 1, each
  downsampling by a [1 2 1] x [1 2 1] / 16 binomial blur at stride 2 with reflection padding).
  Its weights ship inside the ``stlpips-pytorch`` wheel (``pip install -e ".[metrics]"``); the
  network is built here (the package's own modules import torchvision, which does not import
  beside this torch) and only the weights file is read from the installed package, never
  downloaded. Its values are not LPIPS values: it is always reported as ST-LPIPS.

``perceptual_metric()`` returns the best available one (``PerceptualMetric``: its ``name`` says
which) or None. Distances are computed on RGB images [H, W, 3] in [0, 1]; 0 for identical
images, larger is more different.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = [
    "PerceptualMetric",
    "perceptual_metric",
    "lpips_dir",
    "stlpips_weights_path",
    "AlexFeatures",
    "PerceptualNet",
]

_SHIFT = (-0.030, -0.088, -0.188)
_SCALE = (0.458, 0.448, 0.450)
_CHANNELS = (64, 192, 384, 256, 256)
_TORCHVISION_ALEXNET = "alexnet-owt-7be5be79.pth"
MIN_SIZE = 32
"""Smallest image side (pixels) scored; smaller images give NaN."""


def lpips_dir() -> Path:
    """Where LPIPS's weights are looked for (``RIGPAPR_LPIPS_DIR`` or ``~/.cache/rigpapr/lpips``)."""
    return Path(os.environ.get("RIGPAPR_LPIPS_DIR", Path.home() / ".cache" / "rigpapr" / "lpips"))


def stlpips_weights_path() -> Path | None:
    """The ST-LPIPS AlexNet weights inside the installed ``stlpips-pytorch`` package, or None."""
    import importlib.util

    spec = importlib.util.find_spec("stlpips_pytorch")  # locates the package without importing it
    if spec is None or not spec.submodule_search_locations:
        return None
    for loc in spec.submodule_search_locations:
        p = Path(loc) / "weights" / "vST0.0" / "alex_shift_tolerant.pth"
        if p.is_file():
            return p
    return None


class _BlurDown(nn.Module):
    """Depthwise [1 2 1] x [1 2 1] / 16 blur at stride 2 after reflection padding of 2 pixels."""

    def __init__(self, channels: int):
        super().__init__()
        a = torch.tensor([1.0, 2.0, 1.0])
        k = (a[:, None] * a[None, :]) / 16.0
        self.register_buffer("filt", k[None, None].repeat(channels, 1, 1, 1))

    def forward(self, x):
        return F.conv2d(
            F.pad(x, (2, 2, 2, 2), mode="reflect"), self.filt, stride=2, groups=x.shape[1]
        )


class AlexFeatures(nn.Module):
    """AlexNet's five ReLU outputs; ``shift_tolerant`` builds ST-LPIPS's variant."""

    def __init__(self, shift_tolerant: bool):
        super().__init__()
        self.shift_tolerant = shift_tolerant
        self.conv = nn.ModuleList(
            [
                nn.Conv2d(3, 64, 11, stride=1 if shift_tolerant else 4, padding=2),
                nn.Conv2d(64, 192, 5, padding=2),
                nn.Conv2d(192, 384, 3, padding=1),
                nn.Conv2d(384, 256, 3, padding=1),
                nn.Conv2d(256, 256, 3, padding=1),
            ]
        )
        if shift_tolerant:
            self.down = nn.ModuleList([_BlurDown(64), _BlurDown(64), _BlurDown(192)])

    def forward(self, x):
        c = self.conv
        if self.shift_tolerant:
            d = self.down
            h1 = F.relu(d[0](c[0](x)))
            h2 = F.relu(c[1](d[1](F.max_pool2d(h1, 3, 1))))
            h3 = F.relu(c[2](d[2](F.max_pool2d(h2, 3, 1))))
        else:
            h1 = F.relu(c[0](x))
            h2 = F.relu(c[1](F.max_pool2d(h1, 3, 2)))
            h3 = F.relu(c[2](F.max_pool2d(h2, 3, 2)))
        h4 = F.relu(c[3](h3))
        h5 = F.relu(c[4](h4))
        return [h1, h2, h3, h4, h5]


class PerceptualNet(nn.Module):
    """Features + per-depth linear weights (1x1, no bias) -> one distance per image pair."""

    def __init__(self, shift_tolerant: bool):
        super().__init__()
        self.features = AlexFeatures(shift_tolerant)
        self.lins = nn.ModuleList([nn.Conv2d(ch, 1, 1, bias=False) for ch in _CHANNELS])
        self.register_buffer("shift", torch.tensor(_SHIFT)[None, :, None, None])
        self.register_buffer("scale", torch.tensor(_SCALE)[None, :, None, None])

    def forward(self, a, b):
        """a, b: [B, 3, H, W] in [-1, 1] -> [B] distances."""
        fa = self.features((a - self.shift) / self.scale)
        fb = self.features((b - self.shift) / self.scale)
        out = 0.0
        for lin, x, y in zip(self.lins, fa, fb):
            x = x / (torch.sqrt((x * x).sum(1, keepdim=True)) + 1e-10)
            y = y / (torch.sqrt((y * y).sum(1, keepdim=True)) + 1e-10)
            out = out + lin((x - y) ** 2).mean((2, 3))
        return out[:, 0]


def _load(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def _stlpips_net(path: Path) -> PerceptualNet:
    sd = _load(path)
    net = PerceptualNet(shift_tolerant=True)
    conv_keys = ["net.slice1.0", "net.slice2.5", "net.slice3.9", "net.slice4.11", "net.slice5.13"]
    own = {}
    for k, src in enumerate(conv_keys):
        own[f"features.conv.{k}.weight"] = sd[src + ".weight"]
        own[f"features.conv.{k}.bias"] = sd[src + ".bias"]
        own[f"lins.{k}.weight"] = sd[f"lin{k}.model.1.weight"]
    for k, src in enumerate(["net.slice1.1", "net.slice2.4", "net.slice3.8"]):
        own[f"features.down.{k}.filt"] = sd[src + ".filt"]
    own["shift"], own["scale"] = sd["scaling_layer.shift"], sd["scaling_layer.scale"]
    net.load_state_dict(own, strict=True)
    return net.eval()


def _lpips_net(folder: Path) -> PerceptualNet:
    lin = _load(folder / "alex.pth")
    tv = _load(folder / _TORCHVISION_ALEXNET)
    net = PerceptualNet(shift_tolerant=False)
    own = {"shift": net.shift, "scale": net.scale}
    for k, src in enumerate([0, 3, 6, 8, 10]):
        own[f"features.conv.{k}.weight"] = tv[f"features.{src}.weight"]
        own[f"features.conv.{k}.bias"] = tv[f"features.{src}.bias"]
        own[f"lins.{k}.weight"] = lin[f"lin{k}.model.1.weight"]
    net.load_state_dict(own, strict=True)
    return net.eval()


@dataclass
class PerceptualMetric:
    """A loaded perceptual metric. name: "LPIPS (AlexNet, v0.1)" or "ST-LPIPS (AlexNet)";
    source: the weights it read."""

    name: str
    source: str
    net: PerceptualNet

    @property
    def short(self) -> str:
        """Column name: "LPIPS" or "ST-LPIPS"."""
        return self.name.split(" ")[0]

    def distance(self, a, b) -> float:
        """Distance between two RGB images [H, W, 3] (numpy or torch) in [0, 1]."""
        return float(self.distances([a], [b])[0])

    def distances(self, a_list, b_list) -> np.ndarray:
        """Distances [N] between image pairs (RGB [H, W, 3] in [0, 1]); NaN for images smaller than
        ``MIN_SIZE`` pixels on a side (the network's receptive field needs more)."""
        out = []
        with torch.no_grad():
            for a, b in zip(a_list, b_list):
                if min(np.shape(a)[:2]) < MIN_SIZE:
                    out.append(float("nan"))
                    continue
                ta = torch.as_tensor(np.asarray(a, np.float32)).permute(2, 0, 1)[None, :3] * 2 - 1
                tb = torch.as_tensor(np.asarray(b, np.float32)).permute(2, 0, 1)[None, :3] * 2 - 1
                out.append(float(self.net(ta, tb)[0]))
        return np.asarray(out)


_CACHE: dict = {}


def perceptual_metric(prefer_lpips: bool = True) -> PerceptualMetric | None:
    """LPIPS if its two weight files are in ``lpips_dir()`` (and ``prefer_lpips``), else ST-LPIPS
    if ``stlpips-pytorch`` is installed, else None (``pip install -e ".[metrics]"``)."""
    folder = lpips_dir()
    if (
        prefer_lpips
        and (folder / "alex.pth").is_file()
        and (folder / _TORCHVISION_ALEXNET).is_file()
    ):
        key = ("lpips", str(folder))
        if key not in _CACHE:
            _CACHE[key] = PerceptualMetric("LPIPS (AlexNet, v0.1)", str(folder), _lpips_net(folder))
        return _CACHE[key]
    p = stlpips_weights_path()
    if p is None:
        return None
    key = ("stlpips", str(p))
    if key not in _CACHE:
        _CACHE[key] = PerceptualMetric(
            "ST-LPIPS (AlexNet)", "stlpips-pytorch " + p.name, _stlpips_net(p)
        )
    return _CACHE[key]


def missing_hint() -> str:
    """One line saying how to get a perceptual metric."""
    return (
        'no perceptual metric: pip install -e ".[metrics]" (ST-LPIPS), or put LPIPS\'s alex.pth and '
        f"{_TORCHVISION_ALEXNET} in {lpips_dir()}"
    )
