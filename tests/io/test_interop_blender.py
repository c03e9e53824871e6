"""Blender (PyPI ``bpy`` 5.x) imports the written glTF and USD skinned, and plays them as the project
poses them.

bpy pins numpy 1.26 (the project needs numpy 2), so it usually lives in its own environment; the
checks run tests/interop/blender_skin.py in a subprocess with the first Python that has bpy:
this interpreter, ``$RIGPAPR_BPY_PYTHON``, or ``~/.cache/rigpapr/blender-venv/bin/python``
(made by ``python -m venv ~/.cache/rigpapr/blender-venv && ~/.cache/rigpapr/blender-venv/bin/pip install bpy``).
Skipped, with that reason, when none has it.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import interop_ref as R

from rigpapr_io import save  # noqa: E402
from rigpapr_io.synthetic import random_asset  # noqa: E402

SCRIPT = R.BLENDER_SCRIPT
REL_TOL = 1e-5
VENV_PYTHON = Path.home() / ".cache" / "rigpapr" / "blender-venv" / "bin" / "python"


@functools.lru_cache(maxsize=1)
def bpy_python() -> tuple[str | None, str]:
    """(a Python executable with bpy, or None; why not)."""
    cands = []
    if importlib.util.find_spec("bpy") is not None:
        cands.append(sys.executable)
    if os.environ.get("RIGPAPR_BPY_PYTHON"):
        cands.append(os.environ["RIGPAPR_BPY_PYTHON"])
    if VENV_PYTHON.is_file():
        cands.append(str(VENV_PYTHON))
    for py in cands:
        try:
            r = subprocess.run(
                [py, "-c", "import bpy; print(bpy.app.version_string)"],
                capture_output=True,
                text=True,
                timeout=120,
            )
        except (OSError, subprocess.TimeoutExpired):
            continue
        if r.returncode == 0:
            return py, r.stdout.strip().splitlines()[-1]
    return None, (
        "no Python with bpy (Blender as a module): not importable here, $RIGPAPR_BPY_PYTHON unset, "
        f"{VENV_PYTHON} missing; see this module's docstring"
    )


_PY, _WHY = bpy_python()
pytestmark = pytest.mark.skipif(_PY is None, reason=_WHY)


def _blender(path, out, frames):
    r = subprocess.run(
        [_PY, str(SCRIPT), str(path), str(out), *map(str, frames)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if r.returncode != 0:
        raise RuntimeError(f"blender_skin.py failed (exit {r.returncode}): {r.stderr[-2000:]}")
    d = np.load(out)
    objs = {
        str(n): {"armature": bool(d["armature"][i]), "vertices": d[f"vertices_{i}"]}
        for i, n in enumerate(d["names"])
    }
    return objs, json.loads(str(d["meta"]))


def _size(asset) -> float:
    p = asset.points.positions.astype(np.float64)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


FRAMES = (1, 3)


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("blender")
    asset = random_asset(n=64, k=8, b=9, frames=5, clips=1, d=8, seed=21)
    asset.animations[0].fps = 30.0  # not Blender's default 24: the frame/time mapping is exercised
    glb, usd = d / "a.glb", d / "a.usdc"
    save(asset, glb)
    save(asset, usd, mesh_proxy=True)
    return {"asset": asset, "glb": glb, "usd": usd, "dir": d, "tol": REL_TOL * _size(asset)}


def test_blender_gltf_imports_skinned(case):
    a, tol = case["asset"], case["tol"]
    objs, meta = _blender(case["glb"], case["dir"] / "g.npz", FRAMES)
    pts, prx = objs[f"{a.name}_points"], objs[f"{a.name}_proxy"]
    assert pts["armature"] and prx["armature"]
    assert pts["vertices"].shape == (
        len(FRAMES),
        a.num_points,
        3,
    )  # POINTS -> loose vertices, all kept
    proxy = R.read_proxy(case["glb"])
    for t, f in enumerate(FRAMES):
        ref = a.pose(f)
        assert np.abs(ref - a.points.positions).max() > 100 * tol
        assert np.abs(pts["vertices"][t] - ref).max() <= tol  # 8 influences: Blender keeps them all
        assert np.abs(prx["vertices"][t] - R.proxy_at(a, proxy, f)).max() <= tol


def test_blender_usd_mesh_proxy_imports_with_armature_and_plays(case):
    a, tol = case["asset"], case["tol"]
    objs, meta = _blender(case["usd"], case["dir"] / "u.npz", FRAMES)
    assert meta["objects"]["Cloud"]["type"] == "POINTCLOUD"  # Points prim: imported, not skinned
    assert "ARMATURE" not in meta["objects"]["Cloud"]["modifiers"]
    assert any(o["type"] == "ARMATURE" for o in meta["objects"].values())
    prx = objs["Proxy"]
    assert prx["armature"]
    for t, f in enumerate(FRAMES):  # the USD proxy keeps all K influences: centroids are the points
        assert np.abs(R.centroids(prx["vertices"][t]) - a.pose(f)).max() <= tol


def test_blender_catches_a_broken_export(case):
    a, tol = case["asset"], case["tol"]
    bad = case["dir"] / "broken.glb"
    R.corrupt_point_joints(case["glb"], bad)
    objs, _ = _blender(bad, case["dir"] / "b.npz", FRAMES[:1])
    err = np.abs(objs[f"{a.name}_points"]["vertices"][0] - a.pose(FRAMES[0])).max()
    assert err > 1000 * tol, err
