"""Rebuild the README's picture (docs/images/fox_result.png) from a `rigpapr demo` output folder.

    python docs/make_readme_figure.py OUT_DIR [--frames 3,7,11] [--camera cam_02] [--to docs/images/fox_result.png]

Columns: the driving video, the fit with its skeleton and the |difference| x4 (the demo's fit/preview.png,
one 256-px row per frame, labelled with its training-view PSNR), then a novel view, ground truth
and fit (the evaluation's
eval/images/CAMERA/NNNN.png, GT | render, upscaled 2x). Nothing is re-rendered: the picture shows exactly
what the demo wrote. The default camera looks at the far side of the Fox, the side the driving camera
never sees (README, Limitations).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

ROOT = Path(__file__).resolve().parents[1]
ROW = 256  # the demo preview's row height and panel width


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def build(out_dir: Path, frames: list[int], camera: str) -> Image.Image:
    preview = np.asarray(Image.open(out_dir / "fit" / "preview.png").convert("RGB"))
    n_rows = preview.shape[0] // ROW
    head, gap = 28, 6
    width = 3 * ROW + 2 * ROW + gap
    img = Image.new("RGB", (width, head + len(frames) * (ROW + gap)), "white")
    draw = ImageDraw.Draw(img)
    f_head = _font(16)
    for x, t in (
        (6, "driving video (reference)"),
        (ROW + 6, "fit + skeleton"),
        (2 * ROW + 6, "|difference| x4"),
        (3 * ROW + gap + 6, "novel view: ground truth"),
        (4 * ROW + gap + 6, "novel view: fit"),
    ):
        draw.text((x, 6), t, fill="black", font=f_head)
    for r, f in enumerate(frames):
        if f >= n_rows:
            raise SystemExit(f"{out_dir}/fit/preview.png: has {n_rows} frames, asked for frame {f}")
        y = head + r * (ROW + gap)
        img.paste(Image.fromarray(preview[f * ROW : (f + 1) * ROW]), (0, y))
        nv = Image.open(out_dir / "eval" / "images" / camera / f"{f:04d}.png").convert("RGB")
        w, h = nv.size  # GT | 2-px separator | render
        gt, fit = nv.crop((0, 0, h, h)), nv.crop((w - h, 0, w, h))
        img.paste(gt.resize((ROW, ROW), Image.NEAREST), (3 * ROW + gap, y))
        img.paste(fit.resize((ROW, ROW), Image.NEAREST), (4 * ROW + gap, y))
    return img


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--frames", default="3,7,11")
    ap.add_argument("--camera", default="cam_02")
    ap.add_argument("--to", default=str(ROOT / "docs" / "images" / "fox_result.png"))
    a = ap.parse_args(argv)
    img = build(Path(a.out_dir), [int(v) for v in a.frames.split(",")], a.camera)
    img.save(a.to)
    print(a.to)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
