"""Importer for checkpoints of the official PAPR code (zvict/papr), U-Net-free mode.

``model.pth`` is ``{step: state_dict}``. The networks' sizes are read from the tensor
shapes; what the checkpoint does not store (coordinate scale, background logit,
activation, positional-encoding frequencies, top-K renormalisation, LayerNorm eps) comes
from explicit arguments whose defaults are the official ones.

Both key layouts are accepted: ``proximity_attn.embed.embed_{k,q,v}.*`` +
``proximity_attn.attention_layer.{w_k,w_q}`` (mid-2024 on) and ``transformer.embed.*`` +
``transformer.blocks.0.{w_k,w_q}`` (earlier; the block's value/output layers are unused
when it only scores, and are ignored). A checkpoint with a U-Net (``renderer.*`` keys) is
refused: its pixels depend on their neighbours, which the fit's ray sampling cannot honour.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..errors import FormatError
from .renderer import PAPRRenderer
from .settings import RendererSettings


class OfficialCheckpoint(NamedTuple):
    """points [N, 3] float32 in WORLD units (the checkpoint's coordinates / coord_scale),
    features [N, D] float32, influence [N] float32, the configured renderer, the step."""

    points: np.ndarray
    features: np.ndarray
    influence: np.ndarray
    renderer: PAPRRenderer
    step: int


def _pe_tuple(pe_freqs):
    if isinstance(pe_freqs, int):
        return (pe_freqs,) * 3, pe_freqs, (pe_freqs,) * 2
    try:
        k, q, v = pe_freqs
        return tuple(int(x) for x in k), int(q), tuple(int(x) for x in v)
    except (TypeError, ValueError):
        raise FormatError(
            "<arguments>",
            f"pe_freqs: expected an int or (key[3], query, value[2]), got {pe_freqs!r}",
            field="pe_freqs",
        ) from None


def _mlp_weights(sd: dict, prefix: str, path) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Linear layers of an official MLP (``{prefix}mlp.model.{1,3,5,...}``), weight-norm folded."""
    idx = sorted(
        {
            int(m.group(1))
            for k in sd
            for m in [re.match(re.escape(prefix) + r"mlp\.model\.(\d+)\.", k)]
            if m
        }
    )
    if not idx:
        raise FormatError(path, f"no MLP layers found under '{prefix}mlp.model.*'", field=prefix)
    out = []
    for i in idx:
        base = f"{prefix}mlp.model.{i}."
        if base + "weight" in sd:
            w = sd[base + "weight"]
        elif base + "weight_g" in sd and base + "weight_v" in sd:  # torch weight_norm, dim=0
            g, v = sd[base + "weight_g"], sd[base + "weight_v"]
            w = g * v / torch.linalg.vector_norm(v, dim=1, keepdim=True)
        else:
            raise FormatError(path, "linear layer without weight", field=base + "weight")
        b = sd.get(base + "bias")
        if b is None:
            raise FormatError(
                path, "linear layer without bias (bias=False is not supported)", field=base + "bias"
            )
        out.append((w.float(), b.float()))
    return out


def load_official_checkpoint(
    path,
    *,
    coord_scale: float = 10.0,
    bkg_logit: float = 5.0,
    bkg_colour=None,
    activation: str = "relu",
    score_activation: str = "relu",
    pe_freqs=6,
    renormalize: bool = True,
    tau_mode: str = "multiply",
    eps: float = 1e-6,
    max_ray_distance: float | None = None,
    allow_pickle: bool = False,
) -> OfficialCheckpoint:
    """Load an official U-Net-free PAPR ``model.pth``.

    Arguments not stored in the checkpoint (official defaults): ``coord_scale`` 10,
    ``bkg_logit`` 5 (``geoms.background.constant``), ``activation`` "relu" (``ff_act``; or
    "leaky_relu"), ``score_activation`` "relu", ``pe_freqs`` 6 for every input (or
    ``((Lp, Ls, Lt), Lq, (Ls, Lt))``), ``renormalize`` True (``normalize_topk_attn``),
    ``tau_mode`` "multiply", ``eps`` 1e-6. ``bkg_colour`` None takes the checkpoint's
    ``bkg_feats`` (the official background colour, white by default). ``max_ray_distance``
    None reproduces the official selection (no cut-off); the official code also has no
    front-of-camera test, which matters only for points behind the camera.

    The checkpoint is read with ``torch.load(weights_only=True)``; ``allow_pickle=True`` falls
    back to full unpickling for old files that need it (only for files you trust).
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "checkpoint file does not exist")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure of the safe loader
        if not allow_pickle:
            raise FormatError(
                path,
                f"cannot be read with torch.load(weights_only=True): {exc}. "
                "If you trust the file, pass allow_pickle=True",
            ) from None
        try:
            ck = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc2:  # noqa: BLE001
            raise FormatError(path, f"not a torch checkpoint: {exc2}") from None
    if not isinstance(ck, dict) or not ck:
        raise FormatError(path, f"expected {{step: state_dict}}, got {type(ck).__name__}")
    if "points" in ck:  # a bare state dict
        step, sd = -1, ck
    else:
        if len(ck) != 1:
            raise FormatError(
                path, f"expected one {{step: state_dict}} entry, got keys {list(ck)[:5]}"
            )
        ((step, sd),) = ck.items()
        if not isinstance(sd, dict):
            raise FormatError(
                path, f"expected a state dict under step {step!r}, got {type(sd).__name__}"
            )
    try:
        step = int(step)
    except (TypeError, ValueError):
        step = -1
    if any(k.startswith("renderer.") for k in sd):
        raise FormatError(
            path,
            "this checkpoint uses the U-Net renderer (models.use_renderer: true); "
            "only U-Net-free checkpoints (value MLP outputs RGB) can be imported",
            field="renderer.*",
        )
    for need in ("points", "points_influ_scores", "pc_feats", "select_k"):
        if need not in sd:
            raise FormatError(path, "missing tensor", field=need)

    if any(k.startswith("proximity_attn.") for k in sd):
        emb, att = "proximity_attn.embed.", "proximity_attn.attention_layer."
    elif any(k.startswith("transformer.") for k in sd):
        emb, att = "transformer.embed.", "transformer.blocks.0."
        if any(k.startswith("transformer.blocks.1.") for k in sd):
            raise FormatError(
                path,
                "multi-block transformer checkpoints are not supported",
                field="transformer.blocks.1",
            )
    else:
        raise FormatError(
            path, "no 'proximity_attn.*' or 'transformer.*' tensors", field="proximity_attn"
        )
    if any(k.startswith(emb + "embed.") for k in sd):
        raise FormatError(
            path,
            "shared key/query/value embedding (share_embed) is not supported",
            field=emb + "embed",
        )

    key = _mlp_weights(sd, emb + "embed_k.", path)
    query = _mlp_weights(sd, emb + "embed_q.", path)
    value = _mlp_weights(sd, emb + "embed_v.", path)
    ln_k = emb + "embed_k.innorm.a_2" in sd
    ln_q = emb + "embed_q.innorm.a_2" in sd
    if ln_k != ln_q or emb + "embed_v.innorm.a_2" in sd:
        raise FormatError(
            path,
            "LayerNorm must be on both key and query MLPs and not on the value MLP",
            field=emb + "embed_v.innorm",
        )
    if (
        len(key) != len(query)
        or key[0][0].shape[0] != query[0][0].shape[0]
        or key[-1][0].shape[0] != query[-1][0].shape[0]
    ):
        raise FormatError(
            path, "key and query MLPs of different sizes are not supported", field=emb + "embed_q"
        )
    for name in ("w_k", "w_q"):
        if att + name + ".weight" not in sd or att + name + ".bias" not in sd:
            raise FormatError(path, "missing attention projection", field=att + name)

    points = sd["points"].float()
    infl = sd["points_influ_scores"].float().reshape(-1)
    feats = sd["pc_feats"].float()
    N = points.shape[0]
    if (
        points.ndim != 2
        or points.shape[1] != 3
        or infl.shape[0] != N
        or feats.ndim != 2
        or feats.shape[0] != N
    ):
        raise FormatError(
            path,
            f"inconsistent point tensors: points {list(points.shape)}, "
            f"scores {list(sd['points_influ_scores'].shape)}, feats {list(feats.shape)}",
            field="points",
        )
    vout = value[-1][0].shape[0]
    if vout != 3:
        raise FormatError(
            path,
            f"value MLP outputs {vout} channels; U-Net-free checkpoints output 3 (RGB)",
            field=emb + "embed_v",
        )
    width_v = value[0][0].shape[0]
    pe_key, pe_query, pe_value = _pe_tuple(pe_freqs)
    if bkg_colour is None:
        bc = sd.get("bkg_feats")
        bkg_colour = (
            tuple(float(c) for c in bc.reshape(-1)[:3])
            if bc is not None and bc.numel() >= 3
            else (1.0, 1.0, 1.0)
        )
    s = RendererSettings(
        K=int(sd["select_k"]),
        feature_dim=int(feats.shape[1]),
        pe_key=pe_key,
        pe_query=pe_query,
        pe_value=pe_value,
        coord_scale=float(coord_scale),
        bkg_logit=float(bkg_logit),
        bkg_colour=tuple(bkg_colour),
        activation=activation,
        score_activation=score_activation,
        kq_width=int(key[0][0].shape[0]),
        kq_depth=len(key),
        kq_out=int(key[-1][0].shape[0]),
        kq_layernorm=ln_k,
        value_width=int(width_v),
        value_depth=len(value),
        value_skip=None,
        attn_dim=int(sd[att + "w_k.weight"].shape[0]),
        tau_mode=tau_mode,
        renormalize=bool(renormalize),
        max_ray_distance=max_ray_distance,
        eps=float(eps),
    )
    # value skip connection: the layer whose input is wider than the hidden width by the input width
    for i, (w, _) in enumerate(value[1:], start=1):
        if w.shape[1] == width_v + s.value_in_dim:
            s.value_skip = i
    s.validate()
    for name, layers, want in (
        ("embed_k", key, s.key_in_dim),
        ("embed_q", query, s.query_in_dim),
        ("embed_v", value, s.value_in_dim),
    ):
        got = layers[0][0].shape[1]
        if got != want:
            raise FormatError(
                path,
                f"first layer takes {got} inputs, but pe_freqs={pe_freqs!r} (and feature dim "
                f"{s.feature_dim}) give {want}: pass the run's positional-encoding frequencies",
                field=f"{emb}{name}.mlp.model.1.weight",
            )

    r = PAPRRenderer(s)
    sdict = {}
    for mine, layers, pfx in (
        ("key", key, "embed_k"),
        ("query", query, "embed_q"),
        ("value", value, "embed_v"),
    ):
        for i, (w, b) in enumerate(layers):
            sdict[f"{mine}.layers.{i}.weight"] = w
            sdict[f"{mine}.layers.{i}.bias"] = b
        if mine != "value" and ln_k:
            for a, b_ in (("in_norm", "innorm"), ("out_norm", "outnorm")):
                sdict[f"{mine}.{a}.weight"] = sd[f"{emb}{pfx}.{b_}.a_2"].float()
                sdict[f"{mine}.{a}.bias"] = sd[f"{emb}{pfx}.{b_}.b_2"].float()
    for name in ("w_k", "w_q"):
        sdict[f"{name}.weight"] = sd[f"{att}{name}.weight"].float()
        sdict[f"{name}.bias"] = sd[f"{att}{name}.bias"].float()
    ref = r.nets.state_dict()
    for k_, v_ in sdict.items():
        if tuple(v_.shape) != tuple(ref[k_].shape):
            raise FormatError(
                path,
                f"unexpected shape {list(v_.shape)} (expected {list(ref[k_].shape)})",
                field=k_,
            )
    r.nets.load_state_dict(sdict)
    world = (points / float(coord_scale)).numpy().astype(np.float32)
    return OfficialCheckpoint(world, feats.numpy().copy(), infl.numpy().copy(), r, step)
