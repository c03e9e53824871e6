"""Phase 2: Phase 1 trajectories frozen; learn a temporal correction MLP (rotations) and per-point
skinning logits (w_i = softmax(l_i), dense B-wide inside the fit until ``support_from``, then over each
point's top_k joints).

One random frame per iteration (the binding frame excluded when there are others). Loss:

    image (L1 + SSIM [+ LPIPS]) on random patches
  + λ_depth(it) · relative depth + λ_track(it) · 2D tracks   (both decay linearly to 0)
  + w_arap · ARAP over canonical kNN + w_smooth · skin smoothness + w_sparsity · entropy
  + w_correction · (1/TB) Σ ||δ||² + w_composed · (1/TB) Σ α_b ||R_b R_b^c − I||_F²
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from rigpapr_io.kinematics import axis_angle_to_matrix

from .checkpoint import Checkpointer, Interrupt, to_cpu
from .correction import build_correction_mlp
from .problem import PHASE2, FitProblem, stream
from . import terms


@dataclass
class Phase2Result:
    """delta [T, B, 3] corrections; weights [N, B] dense refined weights; history: logged terms."""

    delta: np.ndarray
    weights: np.ndarray
    history: list = field(default_factory=list)
    last: dict = field(default_factory=dict)
    seconds: float = 0.0


@dataclass
class TrackBinding:
    """Tracks tied to cloud points. point_ids [M] long; tracks [T, M, 2]; visibility [T, M] (device tensors);
    probabilities: [M] CPU sampling probabilities of the tracks (None: uniform; see ``balance_by_joint``);
    given: whether they came from a file (see ``Phase1Settings.track_boost_depth``)."""

    point_ids: torch.Tensor
    tracks: torch.Tensor
    visibility: torch.Tensor
    probabilities: torch.Tensor | None = None
    given: bool = True
    """True: the tracks came from a file (CoTracker layout, or ground truth); False: the built-in tracker's."""

    def sample(self, gen: torch.Generator, n: int) -> torch.Tensor:
        """[min(n, M)] track indices on the tracks' device, drawn from ``gen``: uniformly with replacement
        (the fit's original stream), or by ``probabilities`` with replacement."""
        m = self.point_ids.shape[0]
        if self.probabilities is None:
            sel = torch.randint(0, m, (min(m, n),), generator=gen)
        else:
            sel = torch.multinomial(self.probabilities, min(m, n), replacement=True, generator=gen)
        return sel.to(self.point_ids.device)


def balance_by_joint(joints: torch.Tensor) -> torch.Tensor:
    """[M] CPU float64 probabilities: each track 1 / (number of tracks on its point's dominant joint), normalised,
    so every joint that carries tracks is sampled equally often. joints: [M] long, the dominant joint of each
    track's point (``FitProblem.dominant[point_ids]``)."""
    dom = joints.cpu()
    counts = torch.bincount(dom).to(torch.float64)
    p = 1.0 / counts[dom]
    return p / p.sum()


def knn(points: np.ndarray, k: int) -> np.ndarray:
    """[N, k] indices of each point's k nearest other points (scipy cKDTree)."""
    from scipy.spatial import cKDTree

    k = min(k, len(points) - 1)
    if k < 1:
        return np.zeros((len(points), 0), np.int64)
    _, idx = cKDTree(points).query(points, k=k + 1)
    return np.asarray(idx[:, 1:], dtype=np.int64)


def decay(it: int, total: int, end_fraction: float) -> float:
    """Linear decay factor 1 -> 0 reached at ``end_fraction`` of ``total``."""
    return max(0.0, 1.0 - it / max(1.0, end_fraction * total))


def run_phase2(
    prob: FitProblem,
    omega1: np.ndarray,
    root1: np.ndarray,
    tracks: TrackBinding | None,
    ckpt: Checkpointer | None,
    interrupt: Interrupt | None = None,
    progress: bool = True,
    callback=None,
) -> Phase2Result:
    s = prob.settings.phase2
    seed = prob.settings.seed
    dev = prob.device
    t_len, b = prob.num_frames, prob.rig.num_joints
    bind = prob.settings.binding_frame
    omega1_t = torch.as_tensor(omega1, dtype=torch.float32, device=dev)
    root1_t = torch.as_tensor(root1, dtype=torch.float32, device=dev)
    times = torch.arange(t_len, dtype=torch.float32, device=dev) / t_len
    r1 = axis_angle_to_matrix(omega1_t)  # [T, B, 3, 3], fixed
    mlp = build_correction_mlp(b, s.pe_frequencies, s.hidden, seed, dev)
    logits = torch.log(prob.weights0 + s.logit_floor) / s.logit_init_temperature
    logits = logits.clone().requires_grad_(s.refine_weights)
    groups = []
    if s.correction_mlp:
        groups.append({"params": list(mlp.parameters()), "lr": s.lr_mlp, "base": s.lr_mlp})
    else:
        for p in mlp.parameters():
            p.requires_grad_(False)
    if s.refine_weights:
        groups.append({"params": [logits], "lr": s.lr_logits, "base": s.lr_logits})
    opt = torch.optim.Adam(groups) if groups else None
    nbr = torch.as_tensor(knn(prob.points0.cpu().numpy(), s.arap_k), device=dev)
    frames = [f for f in range(t_len) if f != bind] or [bind]
    st = ckpt.state.setdefault("phase2", {}) if ckpt is not None else {}
    start = 0
    if st.get("it") is not None:
        start = st["it"]
        mlp.load_state_dict(st["mlp"])
        with torch.no_grad():
            logits.copy_(st["logits"].to(dev))
        if opt is not None:
            opt.load_state_dict(st["opt"])
    # support_from: from this iteration on, each point's weights live on its top_k joints of that moment
    switch = (
        int(round(s.support_from * s.iterations))
        if s.refine_weights and s.support_from > 0
        else None
    )
    support_idx = (
        st["support"].to(dev) if st.get("support") is not None else None
    )  # [N, top_k] joint indices
    support = None  # [N, B] bool, derived from support_idx

    def mask_of(idx):
        return torch.zeros_like(logits, dtype=torch.bool).scatter_(1, idx, True)

    if support_idx is not None:
        support = mask_of(support_idx)
    history = list(st.get("history", []))
    seconds = float(st.get("seconds", 0.0))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=s.iterations, initial=start, desc="phase 2", unit="it", dynamic_ncols=True)
    t0 = time.perf_counter()
    info = dict(st.get("last", {}))
    hw_norm = float(max(prob.width, prob.height))

    def weights_now():
        """softmax of the logits, over each point's support once it is fixed (``support_from``)."""
        if support is None:
            return torch.softmax(logits, dim=-1)
        return torch.softmax(logits.masked_fill(~support, float("-inf")), dim=-1)

    def corrections():
        if not s.correction_mlp:
            return torch.zeros(t_len, b, 3, device=dev)
        d = mlp(times)
        return d - d[bind : bind + 1]

    try:
        for it in range(start, s.iterations):
            if opt is not None:
                for g in opt.param_groups:
                    g["lr"] = terms.cosine_lr(g["base"], s.lr_end, it, s.iterations)
                opt.zero_grad(set_to_none=True)
            gen = stream(seed, PHASE2, 0, it)
            f = frames[int(torch.randint(0, len(frames), (1,), generator=gen))]
            if switch is not None and it == switch and support is None:
                with torch.no_grad():
                    support_idx = logits.topk(min(s.top_k, b), dim=-1).indices
                support = mask_of(support_idx)
            delta = corrections()
            w = weights_now()
            pts = prob.rig.deform(prob.points0, w, omega1_t[f], root1_t[f], delta[f])
            idx = prob.sample_patches(gen, f, s.patches, s.patch_size, s.foreground_fraction)
            loss, parts, psnr = prob.image_terms(pts, f, idx, s.w_l1, s.w_ssim, s.w_lpips, s.w_mask)
            info = {"it": it, "frame": f, "image": float(loss.detach()), "psnr": psnr, **parts}
            k = s.prior_floor + (1.0 - s.prior_floor) * decay(it, s.iterations, s.prior_decay_end)
            if s.w_depth > 0 and prob.depth is not None and k > 0:
                dl, scale, cnt = prob.depth_terms(
                    pts, f, gen, s.depth_points, prob.settings.phase1.depth_cell, s.depth_scale
                )
                loss = loss + k * s.w_depth * dl
                info.update(depth=float(dl.detach()), depth_scale=scale)
            if s.w_silhouette > 0:
                sl = prob.silhouette_terms(pts, f, gen, s.silhouette_points, s.silhouette_pixels)
                loss = loss + s.w_silhouette * sl
                info["silhouette"] = float(sl.detach())
            if tracks is not None and s.w_track > 0 and k > 0:
                sel = tracks.sample(gen, s.track_points)
                uv, _ = prob.project(pts[tracks.point_ids[sel]])
                tl = terms.track_loss(uv, tracks.tracks[f, sel], tracks.visibility[f, sel], hw_norm)
                loss = loss + k * s.w_track * tl
                info["track_px"] = float(tl.detach()) * hw_norm
            if (s.w_arap > 0 or s.w_smooth > 0 or s.w_sparsity > 0) and nbr.shape[1] > 0:
                n = prob.points0.shape[0]
                sub = torch.randint(0, n, (min(n, s.arap_points),), generator=gen).to(dev)
                nb = nbr[sub]
                if s.w_arap > 0:
                    ar = terms.arap_loss(pts[sub], pts[nb], prob.points0[sub], prob.points0[nb])
                    loss = loss + s.w_arap * ar
                    info["arap"] = float(ar.detach())
                if s.refine_weights and s.w_smooth > 0:
                    sm = terms.skin_smoothness(w[sub], w[nb])
                    loss = loss + s.w_smooth * sm
                    info["smooth"] = float(sm.detach())
                if s.refine_weights and s.w_sparsity > 0:
                    en = terms.weight_entropy(w[sub])
                    loss = loss + s.w_sparsity * en
                    info["entropy"] = float(en.detach())
            if s.correction_mlp and s.w_correction > 0:
                loss = loss + s.w_correction * terms.correction_regularizer(delta)
            if s.correction_mlp and s.w_composed > 0:
                loss = loss + s.w_composed * terms.composed_rotation_penalty(
                    r1, axis_angle_to_matrix(delta), prob.rig.alpha
                )
            info["loss"] = float(loss.detach())
            if opt is not None:
                loss.backward()
                opt.step()
            if it % 10 == 0 or it == s.iterations - 1:
                history.append({k2: v for k2, v in info.items() if isinstance(v, (int, float))})
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{info['loss']:.4f}", psnr=f"{psnr:.2f}")
            nxt = it + 1

            def snapshot(nxt=nxt, info=info):
                st.update(
                    it=nxt,
                    mlp=to_cpu(mlp.state_dict()),
                    logits=logits.detach().cpu().clone(),
                    support=None if support_idx is None else support_idx.cpu(),
                    opt=to_cpu(opt.state_dict()) if opt is not None else None,
                    history=list(history),
                    last=dict(info),
                    seconds=seconds + time.perf_counter() - t0,
                )

            if ckpt is not None and (
                nxt % prob.settings.checkpoint_every == 0 or nxt == s.iterations
            ):
                snapshot()
                ckpt.save()
            if callback is not None:
                callback(2, f, it)
            if interrupt is not None:
                interrupt.check(ckpt, snapshot)
    finally:
        if bar is not None:
            bar.close()
    seconds += time.perf_counter() - t0
    if ckpt is not None:
        st["seconds"] = seconds
    with torch.no_grad():
        delta = corrections().cpu().numpy()
        w = weights_now().cpu().numpy()
    return Phase2Result(delta, w, history, info, seconds)
