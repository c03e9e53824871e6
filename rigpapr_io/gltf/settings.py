"""Options of the glTF writer: ``GltfSettings``, its named presets and how a call resolves them."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["GltfSettings", "PRESETS", "resolve_settings"]


@dataclass(frozen=True)
class GltfSettings:
    """Options of the glTF writer."""

    proxy: bool = True
    """Write the skinned triangle proxy (one octahedron per point) that every engine animates."""
    proxy_max_points: int | None = 65536
    """The proxy covers at most this many points (a deterministic random subset, linked back by
    ``_POINT_INDEX``); None = every point. 65536 points = 393k vertices, which viewers handle;
    a full proxy of a 1M-point cloud would be 6M vertices and larger than the cloud itself."""
    proxy_scale: float = 1.0
    """Octahedron half-size as a multiple of ``points.radius``."""
    gltf_buffer: str = "sidecar"
    """For ``.gltf`` only: 'sidecar' (a ``<stem>.<hash>.bin`` written beside it, atomically) or
    'embed' (a base64 data URI, 4/3 larger)."""

    def __post_init__(self):
        if self.proxy_max_points is not None and int(self.proxy_max_points) < 1:
            raise InputError(f"GltfSettings.proxy_max_points: must be >= 1 or None, got {self.proxy_max_points}")
        if not (np.isfinite(self.proxy_scale) and self.proxy_scale > 0):
            raise InputError(f"GltfSettings.proxy_scale: must be > 0, got {self.proxy_scale}")
        if self.gltf_buffer not in ("sidecar", "embed"):
            raise InputError(f"GltfSettings.gltf_buffer: expected 'sidecar' or 'embed', got {self.gltf_buffer!r}")


PRESETS = {
    "default": GltfSettings(),
    "full_proxy": GltfSettings(proxy_max_points=None),
    "no_proxy": GltfSettings(proxy=False),
    "embedded": GltfSettings(gltf_buffer="embed"),
}


def resolve_settings(settings=None, **options) -> GltfSettings:
    """A GltfSettings from a preset name / instance / None, with keyword overrides."""
    if settings is None:
        settings = PRESETS["default"]
    elif isinstance(settings, str):
        if settings not in PRESETS:
            raise InputError(f"unknown glTF preset {settings!r}; presets: {sorted(PRESETS)}")
        settings = PRESETS[settings]
    elif not isinstance(settings, GltfSettings):
        raise InputError(f"settings: expected GltfSettings or a preset name, got {type(settings).__name__}")
    names = {f.name for f in dataclasses.fields(GltfSettings)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InputError(f"unknown glTF writer option(s) {unknown}; options: {sorted(names)}")
    return dataclasses.replace(settings, **options) if options else settings


