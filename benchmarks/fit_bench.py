"""Benchmark of the motion fit on the bundled Fox sample (issue 5).

    python benchmarks/fit_bench.py [--sample samples/fox] [--frames 16] [--configs full,corrupt_depth,...]
                                   [--threads N] [--out runs/fit_bench] [--write-md benchmarks/fit_results.md]
                                   [--set KEY=JSON ...]   (e.g. --set phase1.w_depth=1.0 --set 'track_balance="joint"')
                                   [--preset quick|paper] [--resume]

``--preset paper`` runs the published budget (meant for a CUDA device: add ``--set 'device="cuda"'``; see
benchmarks/device/check.sh); ``--resume`` continues each configuration's fit from OUT/CONFIG/checkpoint.pt
where one is there (a run cut off by a time limit, e.g. one device call of 10 minutes, goes on in the next).

Configurations (each in its own subprocess, so wall time and peak memory are per fit):
  full             ground-truth depth + ground-truth tracks (the sample's gt/tracks.npz)
  corrupt_depth    corrupted depth (the sample's video/depth_corrupted when present, else the priors
                   engineer's corruption of the exact depth) + gt tracks
  no_priors        no depth, built-in tracker off (Phase 2 without tracks)
  builtin_tracks   ground-truth depth, tracks by the built-in tracker (what `rigpapr demo` runs: a user rarely
                   has tracks as good as ground truth)
  phase1_only, no_depth, no_tracks, no_correction_mlp, no_weight_refinement   the ablations (on "full")
  with_correction_mlp   "full" with Phase 2's correction MLP on (the quick preset has it off, so for quick
                   this is the MLP's ablation the other way round; no_correction_mlp equals "full" there)
  mlp_only         Phase 2 trains the correction MLP alone (with_correction_mlp without weight refinement: the
                   paper's "no weight refinement"). On quick, no_weight_refinement itself leaves Phase 2 nothing to
                   learn, so the fit skips Phase 2 and it equals phase1_only; it is not in the default list.

Expected sample layout (``rigpapr synth`` + ``rigpapr pretrain``): SAMPLE/cloud.usdc (static cloud with
renderer), optional SAMPLE/rig.usdc, SAMPLE/video/{frames,masks,depth}/, SAMPLE/video/camera.json,
SAMPLE/gt/tracks.npz, SAMPLE/gt/novel/ (for novel-view PSNR and Chamfer via rigpapr_fit.evaluate).
Targets: training-view PSNR >= 29 dB, novel-view PSNR >= 24 dB, wall <= 20 min, peak memory <= 4 GiB.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [
    "full",
    "corrupt_depth",
    "no_priors",
    "builtin_tracks",
    "phase1_only",
    "no_depth",
    "no_tracks",
    "with_correction_mlp",
    "mlp_only",
]


def _find(sample: Path, *names):
    for n in names:
        p = sample / n
        if p.exists():
            return p
    return None


def config_settings(
    config: str, frames: int, threads: int | None, overrides=(), preset: str = "quick"
):
    """The fit settings of one configuration: the preset (quick unless said), the overrides, then the
    configuration's ablation."""
    from rigpapr_fit.fit import FitSettings, ablation

    s = FitSettings.preset_named(preset)
    s.max_frames = frames
    s.num_threads = threads
    abl = {
        "full": "full",
        "corrupt_depth": "full",
        "builtin_tracks": "full",
        "with_correction_mlp": "full",
        "mlp_only": "no_weight_refinement",
        "no_priors": "no_priors",
    }.get(config, config)
    if config in ("with_correction_mlp", "mlp_only"):
        overrides = list(overrides) + ["phase2.correction_mlp=true"]
    return ablation(s.with_overrides(list(overrides)), abl)


def run_one(
    sample: Path,
    config: str,
    frames: int,
    out: Path,
    threads: int | None,
    rig_arg: str | None = None,
    overrides=(),
    preset: str = "quick",
    resume: bool = False,
) -> dict:
    """One fit in this process (called in a subprocess by main). rig_arg: a rig asset (e.g. the oracle rig made
    from the true skeleton), else SAMPLE/rig.{usdc,glb}, else the fit auto-rigs."""
    from rigpapr_io import load
    from rigpapr_fit.fit import fit, load_video_inputs

    cloud = load(_find(sample, "cloud.usdc", "cloud.glb", "static/cloud.usdc"))
    rig_path = Path(rig_arg) if rig_arg else _find(sample, "rig.usdc", "rig.glb")
    rig = load(rig_path) if rig_path else None
    depth = _find(sample, "video/depth")
    if config == "corrupt_depth":
        depth = _find(sample, "video/depth_corrupted", "video/depth_noisy")
        if depth is None:
            raise SystemExit("corrupt_depth: the sample has no video/depth_corrupted")
    tracks = _find(sample, "gt/tracks.npz")
    s = config_settings(config, frames, threads, overrides, preset)
    bg = cloud.renderer.settings.get("bkg_colour", (1, 1, 1))
    video = load_video_inputs(
        sample / "video/frames",
        sample / "video/camera.json",
        masks=_find(sample, "video/masks"),
        depth=None if config == "no_priors" else depth,
        tracks=None if config in ("no_priors", "builtin_tracks") else tracks,
        max_frames=frames,
        background=bg,
    )
    import torch

    t0 = time.perf_counter()
    resumed = bool(resume and (out / "checkpoint.pt").exists())
    res = fit(cloud, rig, video, s, out, progress=True, resume=resumed)
    wall = time.perf_counter() - t0
    dev = res.metrics.get("device", "cpu")
    row = {
        "config": config,
        "preset": preset,
        "device": dev,
        "wall_s": wall,
        "resumed": resumed,
        "train_psnr": res.metrics["final"]["psnr_mean"],
        "train_ssim": res.metrics["final"]["ssim_mean"],
        "phase1_psnr": res.metrics["phase1"]["psnr_mean"],
        "phase1_s": res.metrics["phase1"]["seconds"],
        "phase2_s": res.metrics.get("phase2", {}).get("seconds"),
        "priors": res.priors,
        "rig": str(rig_path) if rig_path else "autorig",
    }
    try:  # novel views and Chamfer, scored by rigpapr_fit.evaluate on the reloaded asset
        import rigpapr_io
        from rigpapr_fit.evaluate import evaluate

        ev = evaluate(
            rigpapr_io.load(out / "asset.usdc"), sample, out_dir=out / "eval", max_frames=frames
        )
        rows = {r["set"]: r for r in ev.summary()}
        row.update(
            novel_psnr=rows.get("novel views", {}).get("psnr"),
            eval_train_psnr=rows.get("training view", {}).get("psnr"),
            chamfer=ev.chamfer_mean,
        )
    except Exception as exc:  # noqa: BLE001 - reported in the table, never invented
        row.update(novel_psnr=None, chamfer=None, eval_note=f"{type(exc).__name__}: {exc}")
    row["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    if dev.startswith("cuda"):
        row.update(
            gpu=torch.cuda.get_device_name(torch.device(dev)),
            peak_cuda_gib=torch.cuda.max_memory_allocated(torch.device(dev)) / 2**30,
        )
    return row


def profile(threads: int, device: str = "cpu") -> None:
    """Renderer cost per fit step (the numbers the quick preset is sized by), on the CPU or a CUDA device."""
    import numpy as np
    import torch

    from rigpapr_io.camera import Camera
    from rigpapr_io.render import PAPRRenderer, RendererSettings

    torch.set_num_threads(threads)
    dev = torch.device(device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    r = PAPRRenderer(RendererSettings.preset("cpu")).to(dev)
    for prm in r.parameters():
        prm.requires_grad_(False)
    v = np.random.default_rng(0).normal(size=(20000, 3))
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * [1.0, 0.6, 0.4]
    pts = torch.tensor(v, dtype=torch.float32, device=dev)
    feats, tau = torch.randn(20000, 32, device=dev), torch.ones(20000, device=dev)
    cam = Camera.from_fov(Camera.look_at([0, 0.3, 4], [0, 0, 0]), 128, 128, np.deg2rad(40))
    o, d = (torch.as_tensor(x, dtype=torch.float32, device=dev) for x in cam.rays())
    where = f"{threads} thread(s)" if dev.type == "cpu" else torch.cuda.get_device_name(dev)
    for nr in (1536, 4096, 16384):
        ts = []
        for _ in range(6):
            idx = torch.randint(0, 128 * 128, (nr,), device=dev)
            pp = pts.clone().requires_grad_(True)
            sync()
            t0 = time.perf_counter()
            res = r.render_rays(pp, feats, tau, o[idx], d[idx])
            sync()
            t1 = time.perf_counter()
            res.rgb.sum().backward()
            sync()
            ts.append((t1 - t0, time.perf_counter() - t1))
        fw, bw = np.median(np.array(ts[1:]), 0)
        print(f"{nr} rays, {where}: forward {fw:.4f} s, backward {bw:.4f} s")
    with torch.no_grad():
        sync()
        t0 = time.perf_counter()
        r.render_image(pts, feats, tau, cam)
        sync()
        print(f"full 128x128 image, {where}: {time.perf_counter() - t0:.3f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sample", default=str(ROOT / "samples/fox"))
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument(
        "--rig", default=None, help="rig asset to fit (default: SAMPLE/rig.*, else the auto-rig)"
    )
    ap.add_argument("--out", default="runs/fit_bench")
    ap.add_argument(
        "--write-md", default=None, help="write the results table to this Markdown file"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override a quick-preset setting before the configuration's ablation (repeatable)",
    )
    ap.add_argument("--preset", default="quick", choices=["quick", "paper"])
    ap.add_argument(
        "--resume",
        action="store_true",
        help="continue each configuration's fit from OUT/CONFIG/checkpoint.pt where there is one",
    )
    ap.add_argument("--profile", action="store_true", help="only profile the renderer per fit step")
    ap.add_argument(
        "--device", default="cpu", help="--profile's device (the fit's: --set 'device=\"cuda\"')"
    )
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.profile:
        for t in (1, 2) if a.device == "cpu" else (1,):
            profile(t, a.device)
        return 0
    sample = Path(a.sample)
    if a.one:
        print(
            "RESULT "
            + json.dumps(
                run_one(
                    sample,
                    a.one,
                    a.frames,
                    Path(a.out) / a.one,
                    a.threads,
                    a.rig,
                    a.set,
                    a.preset,
                    a.resume,
                )
            )
        )
        return 0
    if not (sample / "video/frames").exists():
        print(
            f"fit_bench: no sample at {sample} (expected {sample}/video/frames); run rigpapr synth + pretrain first"
        )
        return 2
    rows = []
    for c in a.configs.split(","):
        cmd = [
            sys.executable,
            __file__,
            "--sample",
            str(sample),
            "--frames",
            str(a.frames),
            "--out",
            a.out,
            "--one",
            c,
            "--preset",
            a.preset,
        ] + (["--resume"] if a.resume else [])
        if a.threads:
            cmd += ["--threads", str(a.threads)]
        if a.rig:
            cmd += ["--rig", a.rig]
        for kv in a.set:
            cmd += ["--set", kv]
        p = subprocess.run(cmd, capture_output=True, text=True)
        line = next((ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")), None)
        if line is None:
            rows.append({"config": c, "error": (p.stderr or p.stdout).strip().splitlines()[-1:]})
        else:
            rows.append(json.loads(line[7:]))
        print(rows[-1], flush=True)
    if a.write_md:
        write_md(Path(a.write_md), rows, a)
    return 0


def write_md(path: Path, rows, a) -> None:
    def f(v, fmt):
        return "—" if v is None else format(v, fmt)

    lines = [
        "| config | train PSNR (dB) | train SSIM | Phase 1 PSNR | novel PSNR | Chamfer | wall (min) | peak RSS (GiB) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['config']} | error: {r['error']} | | | | | | |")
            continue
        lines.append(
            f"| {r['config']} | {f(r['train_psnr'], '.2f')} | {f(r['train_ssim'], '.4f')} | "
            f"{f(r['phase1_psnr'], '.2f')} | {f(r.get('novel_psnr'), '.2f')} | {f(r.get('chamfer'), '.3g')} | "
            f"{r['wall_s'] / 60:.1f} | {r['peak_rss_gib']:.2f} |"
        )
    gpus = sorted({r["gpu"] for r in rows if r.get("gpu")})
    head = (
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}"
        f"{', ' + ', '.join(gpus) if gpus else ''}; "
        f"date {datetime.date.today()}; command: `python benchmarks/fit_bench.py --sample {a.sample} "
        f"--frames {a.frames}{' --preset ' + a.preset if a.preset != 'quick' else ''}"
        f"{' --threads ' + str(a.threads) if a.threads else ''}"
        f"{' --rig ' + a.rig if a.rig else ''}{''.join(f' --set {kv!r}' for kv in a.set)}`\n\n"
    )
    path.write_text(
        path.read_text().split("<!-- results -->")[0]
        + "<!-- results -->\n\n"
        + head
        + "\n".join(lines)
        + "\n"
        if path.exists()
        else head + "\n".join(lines) + "\n"
    )


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    raise SystemExit(main())
