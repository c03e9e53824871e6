"""docs/make_readme_figure.py: the README's picture is assembled from a demo folder's own images."""

import numpy as np
import pytest
from PIL import Image

from testkit import ROOT, load_file_module


def _module():
    return load_file_module(ROOT / "docs" / "make_readme_figure.py", "make_readme_figure")


def test_figure_pastes_the_demo_preview_rows_and_the_novel_view_pair(tmp_path):
    mod = _module()
    rng = np.random.default_rng(0)
    (tmp_path / "fit").mkdir()
    preview = rng.integers(
        0, 256, (4 * 256, 768, 3), dtype=np.uint8
    )  # 4 frames of reference | fit | diff
    Image.fromarray(preview).save(tmp_path / "fit" / "preview.png")
    cam = tmp_path / "eval" / "images" / "cam_02"
    cam.mkdir(parents=True)
    pairs = {}
    for f in range(4):
        pair = rng.integers(0, 256, (128, 258, 3), dtype=np.uint8)  # GT | 2 px | render
        Image.fromarray(pair).save(cam / f"{f:04d}.png")
        pairs[f] = pair
    img = np.asarray(mod.build(tmp_path, [1, 3], "cam_02"))
    head, gap = 28, 6
    for r, f in enumerate([1, 3]):
        y = head + r * (256 + gap)
        row = img[y : y + 256]
        np.testing.assert_array_equal(row[:, :768], preview[f * 256 : (f + 1) * 256])
        gt = row[:, 768 + gap : 768 + gap + 256]
        fit = row[:, 768 + gap + 256 : 768 + gap + 512]
        np.testing.assert_array_equal(gt[::2, ::2], pairs[f][:, :128])  # nearest-neighbour 2x
        np.testing.assert_array_equal(fit[1::2, 1::2], pairs[f][:, 130:])
    with pytest.raises(SystemExit, match="has 4 frames, asked for frame 9"):
        mod.build(tmp_path, [9], "cam_02")
