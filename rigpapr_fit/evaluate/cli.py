"""``rigpapr eval ASSET --gt SYNTH_DIR [--out DIR]``: score a fitted asset against synthetic ground truth."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("asset", help="the asset to score (.usdc/.usda/.usdz/.glb/.gltf)")
    parser.add_argument(
        "--gt", required=True, help="a 'rigpapr synth' output folder (the ground truth)"
    )
    parser.add_argument(
        "--out", default=None, help="write report.md, metrics.csv/json, images here"
    )
    parser.add_argument(
        "--mode",
        choices=("fit", "repose"),
        default="fit",
        help="'fit': the asset's own clip vs the GT video it was fitted to (default); 'repose': drive "
        "the asset with the GT's (unseen) clip by joint names - needs the GT skeleton's names",
    )
    parser.add_argument(
        "--reference",
        default=None,
        metavar="SYNTH_DIR[:FRAME]",
        help="'repose' mode: the synth folder (and frame, default 0) whose pose the asset was bound in, "
        "e.g. the Walk sample when scoring under Run (default: the --gt folder's frame 0)",
    )
    parser.add_argument(
        "--clip", default="0", help="the asset's clip in 'fit' mode: index or name (default 0)"
    )
    parser.add_argument(
        "--max-novel", type=int, default=None, help="evaluate only the first N novel cameras"
    )
    parser.add_argument("--no-lpips", action="store_true", help="skip LPIPS (reported as absent)")
    parser.add_argument(
        "--no-perceptual",
        action="store_true",
        help="skip the perceptual metric (LPIPS from a local folder, else ST-LPIPS)",
    )
    parser.add_argument(
        "--device", default=None, help="torch device for rendering (default: CUDA if available)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    import torch

    from rigpapr_io.formats import load

    from .evaluate import evaluate, reference_from_ground_truth

    asset = load(args.asset)
    clip = int(args.clip) if str(args.clip).lstrip("-").isdigit() else args.clip
    ref = None
    if args.reference:
        folder, _, frame = (
            args.reference.rpartition(":") if ":" in args.reference else (args.reference, "", "0")
        )
        ref = reference_from_ground_truth(folder, int(frame or 0))
    rep = evaluate(
        asset,
        args.gt,
        reference_world=ref,
        mode=args.mode,
        clip=clip,
        out_dir=args.out,
        device=torch.device(args.device) if args.device else None,
        max_novel=args.max_novel,
        lpips=not args.no_lpips,
        perceptual=not args.no_perceptual,
        progress=not args.quiet,
    )
    print(rep.to_markdown())
    if args.out:
        print(f"wrote {args.out}/report.md, metrics.csv, metrics.json, contact_sheet.png")
    return 0
