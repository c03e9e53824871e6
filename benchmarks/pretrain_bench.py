"""Held-out PSNR of ``rigpapr pretrain`` against minutes of CPU, on the Fox at 128x128.

    python benchmarks/pretrain_bench.py                       # synthesize the Fox, train `quick`
    python benchmarks/pretrain_bench.py --data runs/fox/static --iters 3000 --eval-every 250
    python benchmarks/pretrain_bench.py --set K=12 --set num_points=3000 --label "K12"

Data: ``rigpapr synth assets/Fox.glb --clip Walk --frames 16 --size 128`` (its
``static/`` folder: 64 training views and 8 held-out views at the binding frame, RGBA on
white), synthesized into ``--work`` when ``--data`` is not given.

Training time excludes the periodic evaluations (each renders the held-out views). The
result is appended as one row to ``--results`` (Markdown) with the machine, date, command,
and a PSNR-vs-minutes curve is written beside it as PNG.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
FOX = HERE.parent / "assets" / "Fox.glb"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import torch

    return f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__} ({torch.get_num_threads()} threads)"


def load_avg() -> str:
    try:
        return " ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "?"


def parse_value(v: str):
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--data",
        default=None,
        help="NeRF-synthetic folder (default: synthesize the Fox into --work)",
    )
    ap.add_argument("--work", default="runs/pretrain_bench", help="scratch folder")
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a PretrainSettings field (JSON value); renderer.X=V for a renderer setting",
    )
    ap.add_argument("--label", default="")
    ap.add_argument("--results", default=str(HERE / "pretrain_results.md"))
    ap.add_argument("--device", default=None)
    args = ap.parse_args(argv)

    from rigpapr_fit.pretrain import PretrainSettings
    from rigpapr_fit.pretrain.pipeline import pretrain

    work = Path(args.work)
    data = Path(args.data) if args.data else work / "fox_walk" / "static"
    if not (data / "transforms_train.json").exists():
        if args.data:
            raise SystemExit(f"{data}: no transforms_train.json")
        cmd = [
            sys.executable,
            "-m",
            "rigpapr_fit.cli",
            "synth",
            str(FOX),
            "--clip",
            "Walk",
            "--frames",
            "16",
            "--size",
            "128",
            "--out",
            str(work / "fox_walk"),
            "--overwrite",
            "--quiet",
        ]
        print(" ".join(cmd))
        subprocess.run(cmd, check=True)
    over: dict = {"eval_every": args.eval_every}
    rover: dict = {}
    for kv in args.set:
        k, _, v = kv.partition("=")
        if k.startswith("renderer."):
            rover[k[len("renderer.") :]] = parse_value(v)
        else:
            over[k] = parse_value(v)
    if args.iters is not None:
        over["iters"] = args.iters
    base = PretrainSettings.preset(args.preset)
    if rover:
        over["renderer_overrides"] = {**base.renderer_overrides, **rover}
    settings = PretrainSettings.preset(args.preset, **over)
    out = work / f"cloud_{int(time.time())}.npz"
    load0 = load_avg()
    t0 = time.perf_counter()
    res = pretrain(data, out, settings, device=args.device)
    wall = time.perf_counter() - t0
    from rigpapr_fit.pretrain.pipeline import load_checkpoint, checkpoint_path

    st = load_checkpoint(checkpoint_path(out))
    evals = [tuple(e) for e in st.get("eval_history", [])]
    evals.append((res.steps, res.metrics["train_seconds"], res.metrics["test_psnr"]))
    # PSNR vs minutes curve
    from rigpapr_fit.pretrain.preview import write_curve_png

    curve = (
        Path(args.results).with_suffix("").as_posix()
        + (f"_{args.label}" if args.label else "")
        + "_curve.png"
    )
    write_curve_png(
        curve,
        [e[1] / 60 for e in evals],
        [e[2] for e in evals],
        points=[(e[1] / 60, e[2]) for e in evals],
        title=f"Fox 128x128, preset {args.preset} {args.label}: held-out PSNR vs training minutes",
        xlabel="minutes",
        ylabel="dB",
    )
    cmd = "python benchmarks/pretrain_bench.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    m = res.metrics
    reached = next((e for e in evals if e[2] >= 30.0), None)
    row = (
        f"| {dt.date.today().isoformat()} | {args.preset} {args.label} | {m['steps']} | {m['num_points']} | "
        f"{m['train_seconds'] / 60:.1f} | {m['test_psnr']:.2f} | {m['test_ssim']:.4f} | "
        f"{'%.1f min' % (reached[1] / 60) if reached else 'no'} | "
        + ", ".join(f"{e[1] / 60:.1f}m:{e[2]:.1f}" for e in evals)
        + f" | load {load0} -> {load_avg()} | `{cmd}` |"
    )
    path = Path(args.results)
    header = (
        "| date | preset | steps | points | train min | held-out PSNR dB | SSIM | >= 30 dB at | "
        "PSNR over time (min:dB) | load avg | command |\n|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    if not path.exists():
        path.write_text(f"# pretrain benchmark\n\nMachine: {machine()}\n\n" + header)
    with open(path, "a") as f:
        f.write(row + "\n")
    print(row)
    print(f"wall {wall / 60:.1f} min; curve {curve}; results {path}")
    return 0


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    raise SystemExit(main())
