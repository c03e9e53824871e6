"""One registry of file formats keyed by suffix: ``save``, ``load`` and ``validate`` dispatch here.

Reading: the path must be a regular file of a bounded size (``rigpapr_io.untrusted``), checked here
once for every format before the format's reader opens it.

A format module provides ``save(asset, path, **options)`` (atomic), ``load(path) -> RiggedPointAsset``
and ``validate(path) -> ValidationReport``; it is imported only when its suffix is used.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from .errors import FormatError
from .untrusted import check_regular_file, reader_guard

FORMATS: dict[str, str] = {
    ".usdc": "rigpapr_io.usd",
    ".usda": "rigpapr_io.usd",
    ".usdz": "rigpapr_io.usd",
    ".usd": "rigpapr_io.usd",
    ".glb": "rigpapr_io.gltf",
    ".gltf": "rigpapr_io.gltf",
}


def format_module(path):
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise FormatError(path, f"unsupported suffix '{suffix}'; expected one of {sorted(FORMATS)}")
    return importlib.import_module(FORMATS[suffix])


def save(asset, path, **options) -> Path:
    """Write ``asset`` to ``path`` (format by suffix), atomically. Returns the path."""
    format_module(path).save(asset, path, **options)
    return Path(path)


def load(path):
    """Read a RiggedPointAsset from ``path`` (format by suffix)."""
    path = Path(path)
    mod = format_module(path)
    check_regular_file(path, "asset")
    with reader_guard(path):
        return mod.load(path)


def validate(path, **options):
    """Validate ``path`` with the official validator of its format plus the project's numeric checks."""
    path = Path(path)
    mod = format_module(path)
    check_regular_file(path, "asset")
    with reader_guard(path):
        return mod.validate(path, **options)
