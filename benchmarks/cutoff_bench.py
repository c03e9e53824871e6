"""What the renderer's ``max_ray_distance`` cut-off costs on a *trained* cloud.

    python benchmarks/cutoff_bench.py [--sample samples/fox] [--out benchmarks/cutoff_results.md]

Renders the sample's static cloud (trained with the default cut-off) at the driving camera's
frame 0 and at the 8 held-out ring views, with the cut-off it was trained with and without any
cut-off, and reports PSNR against the ground truth for both and between them, plus the time.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def psnr(a, b) -> float:
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0 else -10 * np.log10(mse)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample", default=str(ROOT / "samples" / "fox"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "cutoff_results.md"))
    args = ap.parse_args()

    import rigpapr_io
    from rigpapr_io.camera import load_camera, load_nerf_transforms
    from rigpapr_io.render import PAPRRenderer, RendererSettings
    from PIL import Image

    sample = Path(args.sample)
    a = rigpapr_io.load(sample / "cloud.usdc")
    s = RendererSettings.from_dict(a.renderer.settings)
    bg = np.asarray(s.bkg_colour, np.float64)

    def gt(path):
        im = np.asarray(Image.open(path), np.float64) / 255.0
        if im.shape[-1] == 4:
            im = im[..., :3] * im[..., 3:] + bg * (1 - im[..., 3:])
        return im[..., :3]

    views = [
        (
            "driving frame 0",
            load_camera(sample / "video" / "camera.json"),
            gt(sample / "video" / "frames" / "0000.png"),
        )
    ]
    for cam, img in load_nerf_transforms(sample / "static" / "transforms_test.json"):
        views.append((f"ring test {cam.name}", cam, gt(img)))
    P, F, T = (
        torch.as_tensor(x) for x in (a.points.positions, a.points.features, a.points.influence)
    )
    rows = []
    for cut in (s.max_ray_distance, None):
        settings = replace(s, max_ray_distance=cut)
        r = PAPRRenderer.from_state(settings.to_dict(), a.renderer.weights).eval()
        imgs, t0 = [], time.perf_counter()
        with torch.no_grad():
            for _, cam, _ in views:
                imgs.append(r.render_image(P, F, T, cam).rgb.numpy())
        rows.append((cut, imgs, time.perf_counter() - t0))
    lines = []
    for i, (name, _, g) in enumerate(views):
        lines.append(
            f"| {name} | {psnr(rows[0][1][i], g):.2f} | {psnr(rows[1][1][i], g):.2f} | "
            f"{psnr(rows[0][1][i], rows[1][1][i]):.2f} |"
        )
    mean = lambda k: np.mean([psnr(rows[k][1][i], v[2]) for i, v in enumerate(views)])  # noqa: E731
    text = f"""# Cost of the ray cut-off on a trained cloud

Command: `python benchmarks/cutoff_bench.py` — {datetime.date.today().isoformat()}, {platform.machine()},
{os.cpu_count()} cores. Cloud: `{sample / "cloud.usdc"}` ({a.num_points} points, K = {s.K}, trained with
`max_ray_distance` = {s.max_ray_distance} network units, `coord_scale` {s.coord_scale}).

| view | PSNR vs GT, cut-off {s.max_ray_distance} (dB) | PSNR vs GT, no cut-off (dB) | cut-off vs no cut-off (dB) |
|---|---|---|---|
{chr(10).join(lines)}
| **mean** | **{mean(0):.2f}** | **{mean(1):.2f}** | |

Render time for the {len(views)} views: {rows[0][2]:.1f} s with the cut-off, {rows[1][2]:.1f} s without.
A cloud trained with the cut-off never learned what far points should contribute, so removing it
at render time is not free either; the column that matters is the first.
"""
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    main()
