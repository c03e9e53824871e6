"""Measure what each importer does with a written asset: the numbers of docs/interop.md.

    python tools/interop_measure.py [--points 200] [--joints 12] [--out DIR]

For K = 4 and K = 8 influences: max |importer - asset.pose| (world units, and relative to the
asset's bounding-box diagonal) at frames 1 and 3 for three.js (GLTFLoader under Node, the
tools/node script), Babylon.js (NullEngine CPU skinning), Blender glTF and Blender USD (mesh proxy),
the viewer page's IoU / colour error against the independent raster, and the Khronos validator's
counts. Prints a Markdown table; tools that are missing are reported as such.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import importlib.util

TESTS = Path(__file__).resolve().parents[1] / "tests"


def _load(name: str, path: Path):
    """Import a module of the tests from its file (registered under ``name``; sys.path untouched)."""
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


R = _load("interop_ref", TESTS / "interop_ref.py")  # the tests' independent references

FRAMES = (1, 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--joints", type=int, default=12)
    ap.add_argument("--out", default=None, help="keep files and side-by-side images here")
    args = ap.parse_args()

    from rigpapr_io import save
    from rigpapr_io.camera import Camera
    from rigpapr_io.commands import view
    from rigpapr_io.gltf import run_khronos_validator
    from rigpapr_io.synthetic import random_asset

    out = Path(args.out or tempfile.mkdtemp(prefix="rigpapr-interop-"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for k in (4, 8):
        a = random_asset(n=args.points, k=k, b=args.joints, frames=5, clips=2, d=8, seed=100 + k)
        a.points.colors = (
            np.random.default_rng(k).uniform(0.05, 0.75, (a.num_points, 3)).astype(np.float32)
        )
        a.animations[0].fps = 30.0
        size = float(np.linalg.norm(np.ptp(a.points.positions.astype(np.float64), axis=0)))
        glb, usd = out / f"k{k}.glb", out / f"k{k}.usdc"
        save(a, glb)
        save(a, usd, mesh_proxy=True)
        proxy = R.read_proxy(glb)
        poses = {f: a.pose(f) for f in FRAMES}
        proxy_ref = {
            f: R.centroids(R.proxy_at(a, proxy, f)) for f in FRAMES
        }  # float64 LBS of the file's top-4 proxy

        def top4(cents, index=None):
            if k <= 4:
                return ""
            e = max(
                np.abs(c - (proxy_ref[f] if index is None else proxy_ref[f][index])).max()
                for c, f in zip(cents, FRAMES)
            )
            return f"top-4 renormalized; vs the file's own top-4 LBS: {e:.1e}"

        def row(importer, what, err, note=""):
            rows.append((importer, k, what, err, err / size if err is not None else None, note))

        # Khronos
        try:
            rep = run_khronos_validator(glb)["issues"]
            rows.append(
                (
                    "Khronos glTF-Validator",
                    k,
                    "whole file",
                    None,
                    None,
                    f"{rep['numErrors']} errors, {rep['numWarnings']} warnings, "
                    f"{rep['numInfos']} infos, {rep['numHints']} hints",
                )
            )
        except Exception as exc:  # noqa: BLE001 - report, do not stop
            rows.append(("Khronos glTF-Validator", k, "whole file", None, None, f"not run: {exc}"))
        # three.js numeric (tools/node/three_skin.mjs, GLTFLoader + AnimationMixer + SkinnedMesh)
        try:
            p = subprocess.run(
                [
                    "node",
                    str(R.NODE_DIR / "three_skin.mjs"),
                    str(glb),
                    "0",
                    *[repr(f / a.clip(0).fps) for f in FRAMES],
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            d = json.loads(p.stdout)
            c = np.asarray(d["centroids"]).reshape(len(FRAMES), -1, 3)
            row(
                "three.js (GLTFLoader, Node)",
                "proxy centroids vs asset.pose",
                max(np.abs(c[t] - poses[f][d["points"]]).max() for t, f in enumerate(FRAMES)),
                top4(list(c), d["points"]),
            )
        except Exception as exc:  # noqa: BLE001
            rows.append(("three.js (GLTFLoader, Node)", k, "proxy", None, None, f"not run: {exc}"))
        # three.js in Chromium: the viewer page
        if R.chromium_path() and not R.node_available("playwright-core", "three"):
            center = a.points.positions.mean(0)
            cam = Camera.from_fov(Camera.look_at(center + [1.0, 1.5, 12.0], center), 320, 240, 0.8)
            with view.ViewerServer(glb, view.resolve_three_dir()) as srv:
                job = {
                    "chromium": R.chromium_path(),
                    "pages": [
                        {
                            "url": srv.url(camera=cam, exact=True, skeleton=False),
                            "frames": list(FRAMES),
                            "out": str(out / f"k{k}_page"),
                        }
                    ],
                }
                (out / "job.json").write_text(json.dumps(job))
                res = R.run_node("view_shot.mjs", out / "job.json")
            cmp = []
            for f, png in zip(FRAMES, res["pages"][0]["shots"]):
                ref = R.rasterize(R.proxy_at(a, proxy, f), proxy.faces, proxy.colors, cam)
                shot = R.load_png(png)
                cmp.append(R.compare(shot, *ref))
                R.save_side_by_side(out / f"k{k}_page_vs_ref_f{f}.png", shot, ref[0])
            rows.append(
                (
                    f"rigpapr view page (three.js r{res['pages'][0]['info']['threeRevision']}"
                    f", Chromium {res['chromium']})",
                    k,
                    "proxy pixels vs independent raster 320x240",
                    None,
                    None,
                    f"IoU >= {min(c.iou for c in cmp):.4f}, colour MAE <= {max(c.color_mae for c in cmp):.4f}",
                )
            )
        # Babylon
        if not R.node_available("@babylonjs/core", "@babylonjs/loaders"):
            d = R.run_node("babylon_skin.mjs", glb, 0, *[repr(f / a.clip(0).fps) for f in FRAMES])
            m = {x["name"]: x for x in d["meshes"]}
            pp = [
                np.asarray(m[f"{a.name}_points"]["positions"][t]).reshape(-1, 3)
                for t in range(len(FRAMES))
            ]
            px = [
                np.asarray(m[f"{a.name}_proxy"]["positions"][t]).reshape(-1, 3)
                for t in range(len(FRAMES))
            ]
            ver = f"Babylon.js {d['babylonVersion']} (NullEngine)"
            row(
                ver,
                "POINTS vertices vs asset.pose",
                max(np.abs(pp[t] - poses[f]).max() for t, f in enumerate(FRAMES)),
            )
            row(
                ver,
                "proxy centroids vs asset.pose",
                max(np.abs(R.centroids(px[t]) - poses[f]).max() for t, f in enumerate(FRAMES)),
                top4([R.centroids(v) for v in px]),
            )
        # Blender
        blender = _load("test_interop_blender", TESTS / "io" / "test_interop_blender.py")
        _blender, bpy_python = blender._blender, blender.bpy_python

        py, why = bpy_python()
        if py:
            objs, _ = _blender(glb, out / f"k{k}_g.npz", FRAMES)
            ver = f"Blender {why} glTF"
            row(
                ver,
                "POINTS (loose vertices) vs asset.pose",
                max(
                    np.abs(objs[f"{a.name}_points"]["vertices"][t] - poses[f]).max()
                    for t, f in enumerate(FRAMES)
                ),
            )
            row(
                ver,
                "proxy centroids vs asset.pose",
                max(
                    np.abs(R.centroids(objs[f"{a.name}_proxy"]["vertices"][t]) - poses[f]).max()
                    for t, f in enumerate(FRAMES)
                ),
                top4([R.centroids(v) for v in objs[f"{a.name}_proxy"]["vertices"]]),
            )
            objs, _ = _blender(usd, out / f"k{k}_u.npz", FRAMES)
            row(
                f"Blender {why} USD",
                "Mesh proxy centroids vs asset.pose",
                max(
                    np.abs(R.centroids(objs["Proxy"]["vertices"][t]) - poses[f]).max()
                    for t, f in enumerate(FRAMES)
                ),
            )
        else:
            rows.append(("Blender", k, "", None, None, f"not run: {why}"))

    print(
        f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''},"
        f" python {platform.python_version()}; "
        f"date {datetime.date.today()}; {args.points} points, {args.joints} joints, frames {FRAMES}\n"
    )
    print(
        "| importer | K | what | max abs error | relative to size | note |\n|---|---|---|---|---|---|"
    )
    for imp, k, what, err, rel, note in rows:
        e = "" if err is None else f"{err:.2e}"
        r = "" if rel is None else f"{rel:.1e}"
        print(f"| {imp} | {k} | {what} | {e} | {r} | {note} |")
    print(f"\nfiles in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
