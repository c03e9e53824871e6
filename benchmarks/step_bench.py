"""One fit-sized render step (forward + backward w.r.t. the points), timed, with glibc's allocator tuned
(the default) and left alone, each in a fresh interpreter.

    python benchmarks/step_bench.py [--threads 2] [--steps 40]

The step: the bundled Fox cloud (samples/fox/cloud.usdc, ~6.5k points, renderer preset "cpu"), its video
camera, 8 random 16x16 patches centred on the dilated foreground of frame 0 (2,048 rays, ~21,000 ray-point
pairs), loss = mean(rgb^2) + mean(depth), gradient w.r.t. a translation of all points; the networks frozen, as
in the fit. Prints ms/step (mean over --steps after 5 warm-up steps) and the process's minor page faults.
Results: benchmarks/render_results.md ("Fit step").
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one(threads: int, steps: int) -> dict:
    import cv2
    import numpy as np
    import torch

    from rigpapr_io.camera import load_camera
    from rigpapr_io.formats import load
    from rigpapr_io.malloc_tuning import keep_freed_memory
    from rigpapr_io.render.renderer import renderer_from_asset_state

    torch.set_num_threads(threads)
    sample = ROOT / "samples" / "fox"
    a = load(sample / "cloud.usdc")
    ren = renderer_from_asset_state(a.renderer).eval()
    for p in ren.parameters():
        p.requires_grad_(False)
    cam = load_camera(sample / "video" / "camera.json")
    o, d = cam.rays(dtype=torch.float32)
    mask_file = sorted((sample / "video" / "masks").iterdir())[0]
    m = cv2.imread(str(mask_file), cv2.IMREAD_GRAYSCALE) > 127
    fg = np.flatnonzero(cv2.dilate(m.astype(np.uint8), np.ones((5, 5), np.uint8)).reshape(-1))
    p0 = torch.as_tensor(a.points.positions, dtype=torch.float32)
    feats = torch.as_tensor(a.points.features, dtype=torch.float32)
    infl = torch.as_tensor(a.points.influence, dtype=torch.float32)
    g = torch.Generator().manual_seed(0)
    w, h = cam.width, cam.height
    pairs = []

    def step():
        c = torch.as_tensor(fg)[torch.randint(0, len(fg), (8,), generator=g)]
        x0, y0 = (c % w - 8).clamp(0, w - 16), (c // w - 8).clamp(0, h - 16)
        ar = torch.arange(16)
        idx = (
            (y0[:, None, None] + ar[None, :, None]) * w + x0[:, None, None] + ar[None, None, :]
        ).reshape(-1)
        off = torch.zeros(3, requires_grad=True)
        r = ren.render_rays(p0 + off, feats, infl, o[idx], d[idx])
        (r.rgb.square().mean() + r.depth.mean()).backward()
        pairs.append(int((r.indices >= 0).sum()))

    for _ in range(5):
        step()
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    dt = (time.perf_counter() - t0) / steps
    return {
        "allocator_tuned": keep_freed_memory(),
        "threads": threads,
        "ms_per_step": round(dt * 1e3, 1),
        "minor_faults_per_step": round(
            (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / steps
        ),
        "pairs_per_step": round(sum(pairs[5:]) / steps),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        print(json.dumps(one(a.threads, a.steps)))
        return 0
    for mode in ("tuned", "default", "tuned", "default"):  # alternated: the VM's speed drifts
        env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
        if mode == "default":
            env["RIGPAPR_MALLOC"] = "default"
        r = subprocess.run(
            [
                sys.executable,
                __file__,
                "--one",
                "--threads",
                str(a.threads),
                "--steps",
                str(a.steps),
            ],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        print(r.stdout.strip().splitlines()[-1], flush=True)
    return 0


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    raise SystemExit(main())
