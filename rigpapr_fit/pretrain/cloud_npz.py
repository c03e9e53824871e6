"""A static cloud as one ``.npz``: the same content ``static_asset`` carries, for when the USD /
glTF writers are not available (and as a simple interchange for scripts).

Layout (format ``rigpapr.cloud-npz/1``):

- ``positions`` [N,3] float32, ``features`` [N,D] float32, ``influence`` [N] float32,
  ``colors`` [N,3] float32 (optional), ``radius`` scalar;
- ``renderer/<name>`` float32 arrays (the renderer's weights, state-dict order kept in
  ``meta.renderer_weight_order``);
- ``meta``: a JSON string with ``format``, ``name``, ``renderer_settings``, ``cameras`` (the
  project's camera JSON objects), ``provenance`` (``Provenance.to_dict()``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rigpapr_io.asset import PointCloud, Provenance, RendererState, static_asset
from rigpapr_io.atomic import atomic_path
from rigpapr_io.camera import Camera
from rigpapr_io.errors import FormatError

__all__ = ["save_cloud_npz", "load_cloud_npz", "NPZ_FORMAT"]

NPZ_FORMAT = "rigpapr.cloud-npz/1"


def save_cloud_npz(asset, path) -> Path:
    """Write a static-cloud asset (``static_asset(...)``) to ``path`` (.npz), atomically."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise FormatError(path, "save_cloud_npz writes .npz files")
    if asset.num_joints != 1:
        raise FormatError(
            path,
            f"save_cloud_npz stores static clouds (1 joint); this asset has {asset.num_joints}",
        )
    p = asset.points
    arrays = {
        "positions": p.positions,
        "features": p.features,
        "influence": p.influence,
        "radius": np.float64(p.radius),
    }
    if p.colors is not None:
        arrays["colors"] = p.colors
    order = []
    rset = None
    if asset.renderer is not None:
        rset = asset.renderer.settings
        for k, v in asset.renderer.weights.items():
            arrays[f"renderer/{k}"] = v
            order.append(k)
    meta = {
        "format": NPZ_FORMAT,
        "name": asset.name,
        "renderer_settings": rset,
        "renderer_weight_order": order,
        "cameras": [c.to_json() for c in asset.cameras],
        "provenance": asset.provenance.to_dict(),
        "meters_per_unit": asset.meters_per_unit,
        "up_axis": asset.up_axis,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return path


def load_cloud_npz(path):
    """Read a ``.npz`` written by :func:`save_cloud_npz` back into a static-cloud asset."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "file does not exist")
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001
        raise FormatError(path, f"not a readable .npz ({type(exc).__name__}: {exc})") from None
    with z:
        if "meta" not in z.files:
            raise FormatError(path, "missing the 'meta' entry", field="meta")
        try:
            meta = json.loads(str(z["meta"]))
        except json.JSONDecodeError as exc:
            raise FormatError(path, f"meta is not JSON ({exc})", field="meta") from None
        if meta.get("format") != NPZ_FORMAT:
            raise FormatError(
                path,
                f"expected format {NPZ_FORMAT!r}, got {meta.get('format')!r}",
                field="meta.format",
            )
        for k in ("positions", "features", "influence"):
            if k not in z.files:
                raise FormatError(path, "missing array", field=k)
        pc = PointCloud(
            z["positions"],
            z["features"],
            z["influence"],
            z["colors"] if "colors" in z.files else None,
            float(z["radius"]) if "radius" in z.files else 0.0,
        )
        renderer = None
        if meta.get("renderer_settings") is not None:
            weights = {}
            for k in meta.get("renderer_weight_order", []):
                key = f"renderer/{k}"
                if key not in z.files:
                    raise FormatError(path, "renderer weight listed in meta but missing", field=key)
                weights[k] = z[key]
            renderer = RendererState(meta["renderer_settings"], weights)
        cams = [
            Camera.from_json(c, f"{path}:cameras[{i}]")
            for i, c in enumerate(meta.get("cameras", []))
        ]
        prov = Provenance.from_dict(meta.get("provenance", {}))
    asset = static_asset(pc, renderer, cams, prov, name=meta.get("name", "cloud"))
    asset.meters_per_unit = float(meta.get("meters_per_unit", 1.0))
    asset.up_axis = meta.get("up_axis", "Y")
    return asset
