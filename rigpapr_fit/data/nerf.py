"""NeRF-synthetic multi-view folders: cameras, images composited on the background, masks.

A folder holds ``transforms_train.json`` (and usually ``transforms_test.json``) in the
NeRF-synthetic layout (validated against ``schemas/nerf_transforms.schema.json``) and the
RGBA PNGs they name. ``load_views`` reads one split into a :class:`MultiViewData`:

- images are RGBA; RGB is composited on the renderer's background colour
  (``rgb * a + bkg * (1 - a)``, sRGB values taken as they are, docs/conventions.md);
- masks are ``alpha >= mask_threshold``;
- optional downscaling by an integer factor averages premultiplied colour and alpha over
  ``f x f`` blocks (exact box filter) and scales the intrinsics to match.

Every problem a user can cause (missing file, schema mismatch, images of the wrong size,
no alpha channel, a view without foreground) raises ``InputError`` / ``FormatError`` naming
the file and the field, before anything expensive runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rigpapr_io.camera import load_nerf_transforms
from rigpapr_io.errors import InputError

__all__ = ["MultiViewData", "load_views", "read_rgba", "composite", "split_path"]


@dataclass
class MultiViewData:
    """One split of a multi-view data set, ready for training.

    cameras: V cameras (all the same size W x H after any downscaling);
    images: [V, H, W, 3] float32 in [0, 1], composited on ``background``;
    alpha: [V, H, W] float32 in [0, 1]; masks: [V, H, W] bool (alpha >= threshold);
    paths: V source image paths; background: the RGB the images were composited on.
    """

    cameras: list
    images: np.ndarray
    alpha: np.ndarray
    masks: np.ndarray
    paths: list
    background: tuple = (1.0, 1.0, 1.0)
    source: Path | None = None
    notes: dict = field(default_factory=dict)

    @property
    def num_views(self) -> int:
        return len(self.cameras)

    @property
    def height(self) -> int:
        return int(self.images.shape[1])

    @property
    def width(self) -> int:
        return int(self.images.shape[2])


def split_path(root, split: str) -> Path:
    """``root/transforms_<split>.json``; ``root`` may also be the JSON file itself."""
    root = Path(root)
    if root.is_file():
        return root
    return root / f"transforms_{split}.json"


def read_rgba(path) -> np.ndarray:
    """[H, W, 4] float32 in [0, 1] from an 8- or 16-bit RGBA PNG. Raises InputError on a file
    that is missing, unreadable or has no alpha channel."""
    from PIL import Image

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: image does not exist")
    try:
        with Image.open(path) as im:
            mode = im.mode
            if mode in ("I;16", "I;16B", "I"):
                raise InputError(
                    f"{path}: single-channel image; RGBA expected (masks come from alpha)"
                )
            has_alpha = mode in ("RGBA", "LA", "PA") or (mode == "P" and "transparency" in im.info)
            if not has_alpha:
                raise InputError(
                    f"{path}: image mode {mode} has no alpha channel; RGBA expected "
                    "(the masks for carving and the background compositing come from alpha)"
                )
            arr = np.asarray(im.convert("RGBA"))
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - PIL raises many types
        raise InputError(f"{path}: cannot read image ({type(exc).__name__}: {exc})") from None
    return arr.astype(np.float32) / 255.0


def composite(rgba: np.ndarray, background) -> tuple[np.ndarray, np.ndarray]:
    """rgba [..., 4] straight (non-premultiplied) alpha -> (rgb [..., 3], alpha [...])."""
    bkg = np.asarray(background, dtype=np.float32).reshape(3)
    a = rgba[..., 3:4]
    rgb = rgba[..., :3] * a + bkg * (1.0 - a)
    return np.clip(rgb, 0.0, 1.0).astype(np.float32), rgba[..., 3].astype(np.float32)


def _downscale(rgba: np.ndarray, f: int) -> np.ndarray:
    """Box-filter by integer factor ``f`` on premultiplied colour; returns straight alpha."""
    h, w = rgba.shape[:2]
    pm = rgba.copy()
    pm[..., :3] *= pm[..., 3:4]
    pm = pm[: h // f * f, : w // f * f].reshape(h // f, f, w // f, f, 4).mean(axis=(1, 3))
    a = pm[..., 3:4]
    with np.errstate(invalid="ignore", divide="ignore"):
        rgb = np.where(a > 0, pm[..., :3] / np.maximum(a, 1e-12), 0.0)
    return np.concatenate([rgb, a], axis=-1).astype(np.float32)


def load_views(
    root,
    split: str = "train",
    *,
    background=(1.0, 1.0, 1.0),
    downscale: int = 1,
    mask_threshold: float = 0.5,
    require_foreground: bool = True,
    max_views: int | None = None,
    progress: bool = False,
) -> MultiViewData:
    """Read one split of a NeRF-synthetic folder.

    root: the folder (``transforms_<split>.json`` inside) or the JSON file itself.
    downscale: integer factor >= 1 (the image size must be divisible by it).
    require_foreground: every view must contain at least one mask pixel (the carving needs it).
    max_views: keep only the first ``max_views`` frames (evenly spaced) when given.
    """
    path = split_path(root, split)
    if not path.exists():
        raise InputError(
            f"{path}: transforms file does not exist (expected a NeRF-synthetic folder with "
            f"transforms_{split}.json)"
        )
    if not (isinstance(downscale, int) and downscale >= 1):
        raise InputError(f"downscale: expected an integer >= 1, got {downscale!r}")
    entries = load_nerf_transforms(
        path
    )  # FormatError (schema, missing image without w/h) names the field
    if max_views is not None and len(entries) > max_views:
        sel = np.unique(np.linspace(0, len(entries) - 1, max_views).round().astype(int))
        entries = [entries[i] for i in sel]
    # Cheap checks first (existence and sizes from the headers), then the pixels.
    from PIL import Image

    for i, (cam, img) in enumerate(entries):
        if not Path(img).is_file():
            raise InputError(f"{path} [frames/{i}/file_path]: image {img} does not exist")
        try:
            with Image.open(img) as im:
                size = im.size
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{img}: cannot read image ({type(exc).__name__}: {exc})") from None
        if size != (cam.width, cam.height):
            raise InputError(
                f"{img}: image is {size[0]}x{size[1]} but {path.name} [frames/{i}] says "
                f"{cam.width}x{cam.height}"
            )
        if (cam.width, cam.height) != (entries[0][0].width, entries[0][0].height):
            raise InputError(
                f"{img}: image is {cam.width}x{cam.height}, the first view is "
                f"{entries[0][0].width}x{entries[0][0].height}; all views of a split must share one size"
            )
        if cam.width % downscale or cam.height % downscale:
            raise InputError(
                f"downscale {downscale} does not divide the image size {cam.width}x{cam.height}"
            )
    it = entries
    if progress:
        from tqdm import tqdm

        it = tqdm(entries, desc=f"reading {split}", unit="img", leave=False)
    cams, rgbs, alphas, paths = [], [], [], []
    for cam, img in it:
        rgba = read_rgba(img)
        if downscale > 1:
            rgba = _downscale(rgba, downscale)
            cam = cam.resized(cam.width // downscale, cam.height // downscale)
        rgb, a = composite(rgba, background)
        cams.append(cam)
        rgbs.append(rgb)
        alphas.append(a)
        paths.append(Path(img))
    alpha = np.stack(alphas)
    masks = alpha >= mask_threshold
    if require_foreground:
        empty = [str(paths[i]) for i in range(len(paths)) if not masks[i].any()]
        if empty:
            raise InputError(
                f"{len(empty)} view(s) of {path.name} have no foreground in their alpha mask "
                f"(alpha >= {mask_threshold}), e.g. {empty[0]}; the subject must be visible in every view"
            )
    return MultiViewData(
        cams, np.stack(rgbs), alpha, masks, paths, tuple(float(c) for c in background), path
    )


def check_same_subject(train: MultiViewData, test: MultiViewData) -> None:
    """The held-out split must be readable alongside the training split (same background)."""
    if tuple(train.background) != tuple(test.background):
        raise InputError(
            f"{test.source}: composited on {test.background}, training on {train.background}"
        )
