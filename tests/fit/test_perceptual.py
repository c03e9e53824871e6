"""The perceptual metric (rigpapr_fit.evaluate.perceptual): ST-LPIPS built here from the weights the
stlpips-pytorch wheel ships, against the package's own implementation; LPIPS from a local folder."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
import torch
from PIL import Image

from rigpapr_fit.evaluate import perceptual as P

from testkit import WALKER

pytestmark = pytest.mark.skipif(
    P.stlpips_weights_path() is None,
    reason='ST-LPIPS weights not installed: pip install -e ".[metrics]"',
)


def _image(size=64):
    """A natural-looking image: a rendered subject's texture, downsampled."""
    from rigpapr_fit.synth import pose_gltf

    tex = pose_gltf(WALKER).materials[0].texture[..., :3]
    return (
        np.asarray(Image.fromarray((tex * 255).astype(np.uint8)).resize((size, size)), np.float32)
        / 255
    )


def test_identical_is_zero_and_perturbations_order():
    m = P.perceptual_metric(prefer_lpips=False)
    assert m.name == "ST-LPIPS (AlexNet)" and m.short == "ST-LPIPS"
    a = _image()
    assert m.distance(a, a) == 0.0
    rng = np.random.default_rng(0)
    noise = rng.standard_normal(a.shape).astype(np.float32)
    d = [m.distance(a, np.clip(a + s * noise, 0, 1)) for s in (0.02, 0.08, 0.3)]
    assert 0 < d[0] < d[1] < d[2]
    assert np.isnan(m.distance(a[:16, :16], a[:16, :16]))


def test_matches_the_packages_own_implementation(monkeypatch):
    """The package's modules import torchvision, IPython and torchsummary at the top and use none of
    them for the shift-tolerant AlexNet: with those three names stubbed, its own LPIPS class runs."""
    for name in ("torchvision", "torchvision.models", "IPython", "torchsummary"):
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    sys.modules["torchvision"].models = sys.modules["torchvision.models"]
    sys.modules["IPython"].embed = lambda *a, **k: None
    sys.modules["torchsummary"].summary = lambda *a, **k: None
    for k in [k for k in sys.modules if k.startswith("stlpips_pytorch")]:
        monkeypatch.delitem(sys.modules, k)
    from stlpips_pytorch import stlpips

    ref = stlpips.LPIPS(net="alex", variant="shift_tolerant", verbose=False)
    m = P.perceptual_metric(prefer_lpips=False)
    a = _image(48)
    b = np.roll(a, 2, axis=1) * 0.9
    ta, tb = (torch.tensor(x).permute(2, 0, 1)[None] for x in (a, b))
    with torch.no_grad():
        want = float(ref(ta, tb, normalize=True))
    assert want > 0.01
    assert m.distance(a, b) == pytest.approx(want, rel=1e-5)


def test_lpips_is_used_only_from_its_local_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("RIGPAPR_LPIPS_DIR", str(tmp_path))
    assert P.perceptual_metric().name.startswith("ST-LPIPS")  # folder empty: not LPIPS
    g = torch.Generator().manual_seed(0)
    net = P.PerceptualNet(shift_tolerant=False)
    tv = {
        f"features.{i}.{w}": p
        for i, c in zip([0, 3, 6, 8, 10], net.features.conv)
        for w, p in (
            ("weight", torch.randn(c.weight.shape, generator=g) * 0.05),
            ("bias", torch.zeros(c.bias.shape)),
        )
    }
    lin = {
        f"lin{k}.model.1.weight": torch.rand(l.weight.shape, generator=g)
        for k, l in enumerate(net.lins)
    }
    torch.save(tv, tmp_path / "alexnet-owt-7be5be79.pth")
    torch.save(lin, tmp_path / "alex.pth")
    m = P.perceptual_metric()
    assert m.name == "LPIPS (AlexNet, v0.1)" and m.short == "LPIPS"
    a = _image()
    assert m.distance(a, a) == 0.0 and m.distance(a, 1 - a) > 0
    # the weights it read are the ones in the folder
    assert torch.equal(m.net.features.conv[2].weight, tv["features.6.weight"])
