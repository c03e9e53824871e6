"""Options of the USD writer: ``UsdWriteSettings``, its named presets and how a call resolves them."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..errors import AssetError

__all__ = ["UsdWriteSettings", "PRESETS", "resolve_settings"]


@dataclass(frozen=True)
class UsdWriteSettings:
    """Options of the USD writer. ``save(asset, path, preset=..., **fields)`` overrides fields."""

    mesh_proxy: bool = False
    """Also write a skinned ``UsdGeom.Mesh`` proxy (an octahedron per point, 6 vertices / 8 triangles,
    scaled by the point radius) bound to the same skeleton, so DCCs (Blender) show it moving. The
    reader ignores it."""
    proxy_influences: int | None = None
    """Influences per proxy vertex: None keeps all K (the proxy centroids then equal the skinned
    points); 4 keeps the top 4 renormalized (for importers limited to 4)."""
    proxy_scale: float = 1.0
    """Proxy octahedron size as a multiple of the point radius."""
    proxy_purpose: str = "proxy"
    """UsdGeom purpose of the mesh proxy: 'proxy' (the Points become its render purpose and point
    to it through ``proxyPrim``: viewports draw the mesh, renders the Points; Blender imports proxy
    prims only with its importer's Proxy option) or 'default' (both always drawn, and imported by
    Blender's defaults)."""
    exact_copies: bool = True
    """Store float32-exact copies of data a native USD type would round (half scales, rest TRS as
    matrices, float lens attributes), so ``load`` is bit-exact. Off gives a pure-UsdSkel file whose
    reload loses those bits."""


PRESETS: dict[str, UsdWriteSettings] = {
    "default": UsdWriteSettings(),
    "dcc": UsdWriteSettings(mesh_proxy=True, proxy_influences=None, proxy_purpose="default"),
    "engine": UsdWriteSettings(mesh_proxy=True, proxy_influences=4),
}


def resolve_settings(preset: str | UsdWriteSettings | None, options: dict) -> UsdWriteSettings:
    if isinstance(preset, UsdWriteSettings):
        base = preset
    else:
        name = preset or "default"
        if name not in PRESETS:
            raise AssetError("usd.preset", f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
        base = PRESETS[name]
    known = set(UsdWriteSettings.__dataclass_fields__)
    bad = sorted(set(options) - known)
    if bad:
        raise AssetError("usd.options", f"unknown option(s) {bad}; expected some of {sorted(known)}")
    s = replace(base, **options)
    if s.proxy_influences is not None and int(s.proxy_influences) < 1:
        raise AssetError("usd.proxy_influences", f"must be None or >= 1, got {s.proxy_influences}")
    if s.proxy_purpose not in ("proxy", "default"):
        raise AssetError("usd.proxy_purpose", f"expected 'proxy' or 'default', got {s.proxy_purpose!r}")
    if not (math.isfinite(s.proxy_scale) and s.proxy_scale > 0):
        raise AssetError("usd.proxy_scale", f"must be > 0, got {s.proxy_scale}")
    return s
