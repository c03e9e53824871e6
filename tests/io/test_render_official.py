"""Importer of official PAPR checkpoints, against renders made by the official code."""

import numpy as np
import pytest
import torch

from rigpapr_io.errors import FormatError
from rigpapr_io.render import load_official_checkpoint

from testkit import PAPR_OFFICIAL as FIX


@pytest.fixture(scope="module")
def official():
    return load_official_checkpoint(FIX / "model.pth"), np.load(FIX / "reference_renders.npz")


def render(ck, ref, cam):
    o = torch.from_numpy(ref[f"rays_o_{cam}"].reshape(-1, 3)) / 10.0  # checkpoint units -> world
    d = torch.from_numpy(ref[f"rays_d_{cam}"].reshape(-1, 3))
    with torch.no_grad():
        return ck.renderer.render_rays(
            torch.from_numpy(ck.points),
            torch.from_numpy(ck.features),
            torch.from_numpy(ck.influence),
            o,
            d,
        )


@pytest.mark.parametrize("cam", ["front", "side"])
def test_reproduces_official_renders(official, cam):
    ck, ref = official
    s = ck.renderer.settings
    assert (s.K, s.feature_dim, s.kq_depth, s.value_depth, s.value_skip, s.max_ray_distance) == (
        20,
        64,
        5,
        8,
        None,
        None,
    )
    raw = torch.load(FIX / "model.pth", weights_only=True)["0"]["points"].numpy()
    np.testing.assert_allclose(ck.points * 10.0, raw, rtol=1e-6)  # returned in world units
    res = render(ck, ref, cam)
    # official float32 forward vs ours: a float64 evaluation of ours differs from the reference
    # by the same ~5e-6, i.e. this is the reference's own float32 rounding
    np.testing.assert_allclose(res.rgb.numpy(), ref[f"rgb_{cam}"].reshape(-1, 3), rtol=0, atol=2e-5)
    idx, want = res.indices.numpy(), ref[f"topk_index_{cam}"].reshape(-1, 20)
    assert all(set(a) == set(b) for a, b in zip(idx, want))
    attn = ref[f"attn_{cam}"].reshape(-1, 21)
    np.testing.assert_allclose(1.0 - res.alpha.numpy(), attn[:, 20], rtol=0, atol=2e-5)
    for j in range(
        len(idx)
    ):  # point weights, matched by point index (official slots are unordered)
        by_index = dict(zip(want[j].tolist(), attn[j, :20]))
        np.testing.assert_allclose(
            res.weights[j].numpy(), [by_index[i] for i in idx[j].tolist()], rtol=0, atol=2e-5
        )


def test_old_transformer_layout_loads_identically(official, tmp_path):
    ck, ref = official
    sd = torch.load(FIX / "model.pth", weights_only=True)["0"]
    old = {}
    for k, v in sd.items():
        k = k.replace("proximity_attn.embed.", "transformer.embed.")
        k = k.replace("proximity_attn.attention_layer.", "transformer.blocks.0.")
        old[k] = v
    old["transformer.blocks.0.w_v.weight"] = torch.zeros(256, 3)  # unused by a scoring-only block
    torch.save({"1234": old}, tmp_path / "old.pth")
    ck2 = load_official_checkpoint(tmp_path / "old.pth")
    assert ck2.step == 1234
    a, b = ck.renderer.to_state()[1], ck2.renderer.to_state()[1]
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_unet_checkpoint_is_refused(tmp_path):
    sd = dict(torch.load(FIX / "model.pth", weights_only=True)["0"])
    sd["renderer.model.inc.conv.0.weight"] = torch.zeros(8, 32, 3, 3)
    torch.save({"0": sd}, tmp_path / "unet.pth")
    with pytest.raises(FormatError, match="U-Net") as e:
        load_official_checkpoint(tmp_path / "unet.pth")
    assert e.value.field == "renderer.*" and "unet.pth" in str(e.value)


def test_bad_checkpoints(tmp_path):
    with pytest.raises(FormatError, match="does not exist"):
        load_official_checkpoint(tmp_path / "none.pth")
    with pytest.raises(FormatError, match="pe_freqs"):
        load_official_checkpoint(FIX / "model.pth", pe_freqs=4)
    sd = dict(torch.load(FIX / "model.pth", weights_only=True)["0"])
    del sd["pc_feats"]
    torch.save({"0": sd}, tmp_path / "nofeat.pth")
    with pytest.raises(FormatError) as e:
        load_official_checkpoint(tmp_path / "nofeat.pth")
    assert e.value.field == "pc_feats"
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(FormatError, match="weights_only"):
        load_official_checkpoint(tmp_path / "junk.pth")
