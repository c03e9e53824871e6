"""``pretrain(data_dir, out, ...)``: everything ``rigpapr pretrain`` does, as one library call.

1. check the output path (suffix and writer) and read the data (train split, and the test
   split when present) — every input error is raised here, before any training;
2. start fresh (visual-hull carving, networks from the seed) or resume from the checkpoint
   beside ``out``;
3. train with a tqdm bar, checkpointing atomically every ``checkpoint_every`` steps;
4. measure the held-out PSNR/SSIM (LPIPS only where available), write the previews
   (``<out stem>_preview.png``: test views, ground truth | render | |diff| x4, and
   ``<out stem>_curve.png``: training PSNR per step), and save the static-cloud asset with
   the renderer state, the training cameras and the provenance (metrics included).
"""

from __future__ import annotations

import importlib.util
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from rigpapr_io.asset import PointCloud, Provenance, RendererState, static_asset
from rigpapr_io.atomic import atomic_write_text
from rigpapr_io.errors import InputError

from .. import losses
from ..state_io import load_state, save_state
from ..data.nerf import load_views, split_path
from .settings import PretrainSettings
from .trainer import PretrainTrainer

__all__ = [
    "pretrain",
    "PretrainResult",
    "checkpoint_path",
    "save_checkpoint",
    "load_checkpoint",
    "output_writer",
    "save_cloud",
]

WRITER_SUFFIXES = {
    ".usdc": "rigpapr_io.usd",
    ".usda": "rigpapr_io.usd",
    ".usd": "rigpapr_io.usd",
    ".glb": "rigpapr_io.gltf",
    ".gltf": "rigpapr_io.gltf",
    ".npz": None,
}


# Settings a resumed run may change: bookkeeping, and ``iters`` (which extends the schedule).
RESUME_FREE = (
    "iters",
    "torch_threads",
    "eval_every",
    "checkpoint_every",
    "render_batch_rays",
    "max_test_views",
)


@dataclass
class PretrainResult:
    """What a finished run produced. metrics as stored in the asset's provenance."""

    out: Path
    steps: int
    num_points: int
    metrics: dict
    preview: Path | None = None
    curve: Path | None = None
    checkpoint: Path | None = None
    asset: object = field(default=None, repr=False)


def checkpoint_path(out) -> Path:
    """The checkpoint beside the output: ``<dir>/<stem>.pretrain.ckpt``."""
    out = Path(out)
    return out.with_name(out.stem + ".pretrain.ckpt")


def output_writer(out) -> str | None:
    """Check that ``out`` can be written: returns the writer module name (None for .npz).
    Raises InputError for an unknown suffix or a writer that is not installed."""
    out = Path(out)
    suf = out.suffix.lower()
    if suf not in WRITER_SUFFIXES:
        raise InputError(
            f"--out {out}: unsupported suffix '{suf}'; expected one of {sorted(WRITER_SUFFIXES)}"
        )
    mod = WRITER_SUFFIXES[suf]
    if mod is not None and importlib.util.find_spec(mod) is None:
        raise InputError(
            f"--out {out}: the {suf} writer ({mod}) is not available in this checkout yet; "
            "write .npz instead (same content, rigpapr_fit.pretrain.load_cloud_npz reads it)"
        )
    return mod


def save_cloud(asset, out) -> Path:
    """Write a static-cloud asset by suffix: .npz here, anything else through ``rigpapr_io.save``."""
    out = Path(out)
    if out.suffix.lower() == ".npz":
        from .cloud_npz import save_cloud_npz

        return save_cloud_npz(asset, out)
    import rigpapr_io

    return rigpapr_io.save(asset, out)


def save_checkpoint(trainer: PretrainTrainer, path) -> Path:
    """``trainer.state_dict()`` as tensors and plain values, written atomically (``rigpapr_fit.state_io``)."""
    return save_state(path, trainer.state_dict())


def load_checkpoint(path) -> dict:
    """Read a pretrain checkpoint without unpickling arbitrary objects (InputError naming the file)."""
    return load_state(path, "pretrain checkpoint")


def _load_data(data_dir, settings: PretrainSettings, background, progress: bool):
    data_dir = Path(data_dir)
    if not data_dir.exists():
        raise InputError(f"{data_dir}: data folder does not exist")
    train = load_views(
        data_dir,
        "train",
        background=background,
        downscale=settings.downscale,
        max_views=settings.max_train_views,
        progress=progress,
    )
    test = None
    if split_path(data_dir, "test").exists() and not data_dir.is_file():
        test = load_views(
            data_dir,
            "test",
            background=background,
            downscale=settings.downscale,
            max_views=settings.max_test_views,
            require_foreground=False,
            progress=progress,
        )
    return train, test


def _renderer_background(settings: PretrainSettings):
    from rigpapr_io.render import RendererSettings

    rs = RendererSettings.preset(settings.renderer_preset)
    return tuple(settings.renderer_overrides.get("bkg_colour", rs.bkg_colour))


def pretrain(
    data_dir,
    out,
    settings: PretrainSettings | None = None,
    *,
    resume: bool = False,
    device=None,
    progress: bool = True,
    stop_after: int | None = None,
    log=print,
    write_previews: bool = True,
):
    """Train a static cloud from the NeRF-synthetic folder ``data_dir`` and save it to ``out``.

    settings: default ``PretrainSettings.preset("quick")``; when resuming, the checkpoint's settings
    are used (``settings.iters`` may extend the run; any other difference is an error).
    stop_after: stop after this global step with a checkpoint and return None (an interruption).
    Returns a :class:`PretrainResult`.
    """
    out = Path(out)
    output_writer(out)
    ckpt = checkpoint_path(out)
    state = None
    if resume:
        if ckpt.is_file():
            state = load_checkpoint(ckpt)
            saved = PretrainSettings.from_dict(state["settings"])
            if settings is not None:
                a, b = saved.to_dict(), settings.to_dict()
                diff = sorted(k for k in a if a[k] != b[k] and k not in RESUME_FREE)
                if diff:
                    raise InputError(
                        f"--resume: the settings differ from the checkpoint's in {diff[:4]} "
                        f"({ckpt}); resume with the same preset/options or start afresh"
                    )
                for k in RESUME_FREE:
                    setattr(saved, k, getattr(settings, k))
                state["settings"] = saved.to_dict()
            settings = saved
            log(f"resuming from {ckpt} at step {state['step']}")
        else:
            log(f"--resume: no checkpoint at {ckpt}; starting afresh")
    settings = settings or PretrainSettings.preset("quick")
    settings.validate()
    train, test = _load_data(data_dir, settings, _renderer_background(settings), progress)
    if test is None:
        log(
            f"note: {Path(data_dir) / 'transforms_test.json'} not found; no held-out PSNR will be measured"
        )
    t_setup = time.perf_counter()
    if state is not None:
        trainer = PretrainTrainer.from_state(state, train, test, device)
    else:
        trainer = PretrainTrainer(settings, train, test, device)
        log(
            f"initialized {trainer.num_points} points on the carved visual hull "
            f"(extent {trainer.hull_extent:.4g}, coord_scale {trainer.renderer.settings.coord_scale:.4g}) "
            f"in {time.perf_counter() - t_setup:.1f} s"
        )
    lpips_state = trainer.enable_lpips()
    until = settings.iters if stop_after is None else min(stop_after, settings.iters)
    trainer.train(until, progress=progress, checkpoint=lambda t: save_checkpoint(t, ckpt))
    save_checkpoint(trainer, ckpt)
    if trainer.step_count < settings.iters:
        log(f"stopped at step {trainer.step_count}; checkpoint {ckpt}")
        return None
    return finish(
        trainer, out, data_dir, lpips_state, log=log, write_previews=write_previews, checkpoint=ckpt
    )


def finish(
    trainer: PretrainTrainer,
    out,
    data_dir,
    lpips_state: str = "not requested",
    *,
    log=print,
    write_previews: bool = True,
    checkpoint=None,
) -> PretrainResult:
    """Evaluate, write previews, save the asset."""
    out = Path(out)
    s = trainer.settings
    metrics: dict = {
        "steps": trainer.step_count,
        "num_points": trainer.num_points,
        "train_seconds": round(trainer.elapsed_s, 2),
    }
    lp_fn = None
    try:
        lp_fn = losses.load_lpips("vgg", trainer.device)
        lp_status = "available"
    except losses.LpipsUnavailable as exc:
        lp_status = f"absent: {exc}"
    preview = curve = None
    if trainer.test_data is not None:
        ev = trainer.evaluate(lpips_fn=lp_fn, progress=False)
        metrics.update(
            {
                "test_psnr": round(ev.psnr, 4),
                "test_ssim": round(ev.ssim, 5),
                "test_psnr_per_view": [round(p, 4) for p in ev.per_view_psnr],
                "test_views": trainer.test_data.num_views,
                "test_lpips": ev.lpips,
            }
        )
        from rigpapr_fit.evaluate.perceptual import missing_hint, perceptual_metric

        pm = perceptual_metric()
        metrics["perceptual_metric"] = pm.name if pm is not None else "none: " + missing_hint()
        if pm is not None:
            d = pm.distances(
                [np.asarray(x)[..., :3] for x in ev.renders],
                [np.asarray(x)[..., :3] for x in ev.targets],
            )
            metrics["test_perceptual"] = (
                round(float(np.nanmean(d)), 5) if np.isfinite(d).any() else None
            )
        log(
            f"held-out PSNR {ev.psnr:.2f} dB, SSIM {ev.ssim:.4f} over {trainer.test_data.num_views} test views"
            + ("" if ev.lpips is None else f", LPIPS {ev.lpips:.4f}")
            + (
                f", {pm.short} {metrics['test_perceptual']:.4f}"
                if pm is not None and metrics.get("test_perceptual") is not None
                else ""
            )
        )
        if write_previews:
            from .preview import write_comparison_png

            n = min(3, len(ev.renders))
            scale = max(1, 256 // max(trainer.test_data.height, 1))
            preview = write_comparison_png(
                out.with_name(out.stem + "_preview.png"),
                list(zip(ev.targets[:n], ev.renders[:n])),
                scale=scale,
            )
    if write_previews and trainer.history:
        from .preview import write_curve_png

        h = np.asarray(trainer.history, np.float64)
        win = max(1, len(h) // 100)
        sm = np.convolve(h[:, 2], np.ones(win) / win, mode="valid")
        pts = [(trainer.step_count, metrics["test_psnr"])] if "test_psnr" in metrics else None
        curve = write_curve_png(
            out.with_name(out.stem + "_curve.png"),
            h[win - 1 :, 0],
            sm,
            title="training-batch PSNR (line), held-out PSNR (dot)",
            xlabel="step",
            ylabel="dB",
            points=pts,
        )
    metrics["lpips"] = lp_status
    prov = Provenance(
        tool="rigpapr pretrain",
        settings={"pretrain": s.to_dict(), "renderer": trainer.renderer.settings.to_dict()},
        metrics=metrics,
        notes={
            "initialization": "visual hull carved from the training masks (voxel carving), "
            "points sampled on its surface voxels with jitter",
            "lpips_loss": lpips_state,
            "device": str(trainer.device),
            "torch": torch.__version__,
        },
    )
    data_dir = Path(data_dir)
    for split in ("train", "test"):
        p = split_path(data_dir, split)
        if p.exists():
            prov.add_source(p, f"transforms_{split}")
    rs, weights = trainer.renderer.to_state()
    pc = PointCloud(
        trainer.points.detach().cpu().numpy(),
        trainer.features.detach().cpu().numpy(),
        trainer.tau.detach().cpu().numpy(),
    )
    asset = static_asset(
        pc, RendererState(rs, weights), trainer.train_data.cameras, prov, name=out.stem
    )
    from rigpapr_io.render.bake import with_baked_colors

    asset = with_baked_colors(asset)  # display colours for viewers that cannot run the renderer
    save_cloud(asset, out)
    atomic_write_text(out.with_name(out.stem + "_metrics.json"), json.dumps(metrics, indent=2))
    log(f"wrote {out} ({trainer.num_points} points)")
    return PretrainResult(
        out,
        trainer.step_count,
        trainer.num_points,
        metrics,
        preview,
        curve,
        Path(checkpoint) if checkpoint else None,
        asset,
    )
