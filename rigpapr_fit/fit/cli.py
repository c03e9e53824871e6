"""``rigpapr fit``: fit a rig's motion to a fixed-viewpoint video (Phase 1 + Phase 2).

    rigpapr fit --cloud CLOUD --video VIDEO --camera CAM --out DIR [--rig RIG --masks M --depth D
                --tracks T --preset quick|paper --settings JSON --set KEY=JSON --resume --seed S
                --device cpu|cuda]

Writes DIR/asset.usdc, DIR/asset.glb, DIR/fit_settings.json, DIR/metrics.json, DIR/preview.mp4,
DIR/preview.png and DIR/checkpoint.pt (for --resume).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cloud",
        required=True,
        help="static cloud asset with its renderer (rigpapr pretrain output)",
    )
    p.add_argument(
        "--video", required=True, help="driving video: a video file or a folder of frames"
    )
    p.add_argument(
        "--camera", required=True, help="the video's camera (JSON, schemas/camera.schema.json)"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--rig", help="rigged asset made from this cloud (rigpapr rig); default: auto-rig the cloud"
    )
    p.add_argument(
        "--masks",
        help="foreground masks: folder of per-frame images or a .npy stack "
        "(default: derived from the background colour)",
    )
    p.add_argument(
        "--depth", help="depth prior: folder of per-frame .exr/.npy or a .npy stack, any scale"
    )
    p.add_argument(
        "--tracks", help="2D tracks (.npz, CoTracker layout); default: the built-in tracker"
    )
    from .settings import ABLATIONS, PRESETS

    p.add_argument(
        "--preset", default="quick", choices=sorted(PRESETS), help="settings preset (default quick)"
    )
    p.add_argument("--settings", help="a fit_settings.json to use instead of a preset")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        dest="overrides",
        help="override one setting of the preset or --settings file, e.g. --set phase1.w_depth=1.0 "
        "--set 'track_balance=\"joint\"' (repeatable; see fit_settings.json for the keys)",
    )
    p.add_argument(
        "--ablation",
        default="full",
        choices=list(ABLATIONS),
        help="switch one part of the method off",
    )
    p.add_argument("--frames", type=int, help="use only the first N frames")
    p.add_argument(
        "--fps", type=float, help="frame rate of a frame folder (default: the video's, else 30)"
    )
    p.add_argument(
        "--binding-frame",
        type=int,
        default=None,
        help="frame the cloud was reconstructed in (default 0)",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue an interrupted fit from DIR/checkpoint.pt"
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument(
        "--device",
        default=None,
        help="torch device: cpu, cuda, cuda:1 (default: cuda if available)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads during the fit (default: torch's)",
    )
    p.add_argument("--no-preview", action="store_true", help="skip preview.mp4 / preview.png")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    from rigpapr_io import load
    from rigpapr_io.errors import InputError

    from .api import fit
    from .inputs import load_video_inputs
    from .settings import FitSettings, ablation

    if args.settings:
        path = Path(args.settings)
        if not path.exists():
            raise InputError(f"--settings: {path} does not exist")
        s = FitSettings.from_json(path.read_text(), where=str(path))
    else:
        s = FitSettings.preset_named(args.preset)
    if args.overrides:
        s = s.with_overrides(args.overrides)
    s = ablation(s, args.ablation)
    if args.seed is not None:
        s.seed = args.seed
    if args.device is not None:
        s.device = args.device
    if args.frames is not None:
        s.max_frames = args.frames
    if args.binding_frame is not None:
        s.binding_frame = args.binding_frame
    if args.threads is not None:
        s.num_threads = args.threads
    if args.no_preview:
        s.write_preview = False
    s.validate()
    cloud = load(args.cloud)
    rig = load(args.rig) if args.rig else None
    bg = (
        (cloud.renderer.settings or {}).get("bkg_colour", (1.0, 1.0, 1.0))
        if cloud.renderer is not None
        else (1, 1, 1)
    )
    video = load_video_inputs(
        args.video,
        args.camera,
        masks=args.masks,
        depth=args.depth,
        tracks=args.tracks,
        fps=args.fps,
        max_frames=s.max_frames,
        background=bg,
    )
    srcs = [("cloud", args.cloud)] + ([("rig", args.rig)] if args.rig else [])
    res = fit(
        cloud, rig, video, s, args.out, resume=args.resume, progress=not args.quiet, sources=srcs
    )
    m = res.metrics
    print(
        f"rigpapr fit: {m['frames']} frames, {m['points']} points, {m['joints']} joints on {m['device']}"
    )
    for ph in ("phase1", "final"):
        if ph in m:
            print(f"  {ph:<7} PSNR {m[ph]['psnr_mean']:.2f} dB  SSIM {m[ph]['ssim_mean']:.4f}")
    print(f"  priors: {res.priors}")
    for k, p in res.paths.items():
        print(f"  wrote {p}")
    return 0
