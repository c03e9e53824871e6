"""Where the Node.js packages RigPAPR uses are installed: the Khronos glTF validator
(``rigpapr validate``) and three.js (``rigpapr view``).

A "node folder" is a folder with ``node_modules/<package>`` in it. Looked up in this order:

1. ``$RIGPAPR_NODE_DIR`` when it is set (then only there);
2. ``tools/node`` of a source checkout (``npm ci --prefix tools/node`` installs every package the
   project and its tests use, at the versions of ``tools/node/package-lock.json``);
3. the cache ``$XDG_CACHE_HOME/rigpapr/node`` (default ``~/.cache/rigpapr/node``), for an installed
   package: ``npm install --prefix ~/.cache/rigpapr/node gltf-validator@2.0.0-dev.3.10``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

NODE_DIR_ENV = "RIGPAPR_NODE_DIR"
SOURCE_NODE_DIR = Path(__file__).resolve().parents[1] / "tools" / "node"
"""``tools/node`` of the source checkout this package runs from (absent in an installed wheel)."""
GLTF_VALIDATOR = "gltf-validator"
GLTF_VALIDATOR_VERSION = "2.0.0-dev.3.10"


def cache_node_dir() -> Path:
    """The documented cache folder: ``$XDG_CACHE_HOME/rigpapr/node`` (default ``~/.cache/rigpapr/node``)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rigpapr" / "node"


def node_dirs() -> list[Path]:
    """The node folders searched, in order (see the module docstring)."""
    env = os.environ.get(NODE_DIR_ENV)
    if env:
        return [Path(env).expanduser()]
    return [SOURCE_NODE_DIR, cache_node_dir()]


def find_package(name: str) -> Path | None:
    """``<node folder>/node_modules/<name>`` of the first node folder that has it, else None."""
    for d in node_dirs():
        p = d / "node_modules" / name
        if p.is_dir():
            return p
    return None


def missing(name: str, version: str) -> str | None:
    """None when ``node`` is on PATH and package ``name`` is found; else why not, with the fix."""
    if shutil.which("node") is None:
        return "Node.js ('node') is not on PATH"
    if find_package(name) is not None:
        return None
    tried = ", ".join(str(d) for d in node_dirs())
    return (
        f"npm package {name} not found (looked in {tried}): run `npm ci --prefix tools/node` in a source "
        f"checkout, or `npm install --prefix {cache_node_dir()} {name}@{version}`, or set ${NODE_DIR_ENV} "
        f"to a folder with node_modules/{name}"
    )
