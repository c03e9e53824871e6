"""Data loading for the fit: NeRF-synthetic multi-view folders (cameras, images, masks)."""

from .nerf import MultiViewData, composite, load_views, read_rgba, split_path  # noqa: F401
