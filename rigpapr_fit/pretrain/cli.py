"""``rigpapr pretrain DIR --out CLOUD``: train a static PAPR cloud from NeRF-synthetic data."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "data",
        metavar="DIR",
        help="NeRF-synthetic folder with transforms_train.json "
        "(and transforms_test.json for the held-out PSNR)",
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="CLOUD",
        help="output static cloud: .usdc/.usda/.glb/.gltf (through rigpapr_io.save) or .npz; "
        "checkpoints, previews and metrics are written beside it",
    )
    from .settings import PRESETS

    parser.add_argument(
        "--preset",
        default="quick",
        choices=sorted(PRESETS),
        help="training preset (quick: 2-core CPU in minutes; paper: the published recipe on a GPU)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue exactly from the checkpoint beside CLOUD (<stem>.pretrain.ckpt)",
    )
    parser.add_argument(
        "--iters", type=int, default=None, help="number of steps (default: the preset's)"
    )
    parser.add_argument(
        "--seed", type=int, default=None, help="random seed (default: the preset's)"
    )
    parser.add_argument(
        "--points", type=int, default=None, help="initial number of points (default: the preset's)"
    )
    parser.add_argument(
        "--downscale", type=int, default=None, help="integer image downscale factor"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads while training (default: torch's); 1 is often fastest on a shared CPU",
    )
    parser.add_argument(
        "--device", default=None, help="torch device (default: cuda if available, else cpu)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from .pipeline import pretrain
    from .settings import PretrainSettings

    over = {}
    if args.iters is not None:
        over["iters"] = args.iters
    if args.seed is not None:
        over["seed"] = args.seed
    if args.points is not None:
        over["num_points"] = args.points
        over["max_points"] = max(args.points * 2, PretrainSettings.preset(args.preset).max_points)
    if args.threads is not None:
        over["torch_threads"] = args.threads
    if args.downscale is not None:
        over["downscale"] = args.downscale
    settings = PretrainSettings.preset(args.preset, **over)
    res = pretrain(
        args.data,
        args.out,
        settings,
        resume=args.resume,
        device=args.device,
        progress=not args.no_progress,
    )
    if res is None:
        return 0
    m = res.metrics
    if "test_psnr" in m:
        print(f"held-out PSNR: {m['test_psnr']:.2f} dB ({m['test_views']} views)")
    return 0
