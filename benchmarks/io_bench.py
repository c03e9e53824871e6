"""Interchange speed and memory: write/read .usdc and .glb against numpy.save/numpy.load of the
same arrays, peak memory against the arrays' own bytes, and asset.pose LBS throughput against
UsdSkel.SkinPointsLBS on the same data.

    python benchmarks/io_bench.py [--points 1000000] [--out benchmarks/io_results.md]

Each operation runs in a fresh subprocess so its peak RSS is its own.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def build_asset(n, d=32, k=8, b=64, t=40, seed=0):
    import torch

    from rigpapr_io.asset import (
        Animation,
        PointCloud,
        RiggedPointAsset,
        Skeleton,
        Skin,
        RendererState,
    )
    from rigpapr_io.asset import normalize_float32
    from rigpapr_io.kinematics import axis_angle_to_quat

    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(max(0, j - 4), j)) for j in range(1, b)]
    pos = rng.normal(size=(b, 3)) * 0.3
    skel = Skeleton.from_joint_positions([f"j{j}" for j in range(b)], parents, np.cumsum(pos, 0))
    pc = PointCloud(
        rng.normal(size=(n, 3)).astype(np.float32),
        rng.normal(size=(n, d)).astype(np.float32),
        rng.random(n, dtype=np.float32),
        rng.random((n, 3), dtype=np.float32),
    )
    idx = (np.arange(k)[None, :] + rng.integers(0, b, (n, 1))) % b
    w = -np.sort(-rng.random((n, k)), axis=1)
    w32 = normalize_float32(w)
    skin = Skin(idx.astype(np.int32), w32)
    rot = (
        axis_angle_to_quat(torch.tensor(rng.normal(size=(t, b, 3)) * 0.3))
        .numpy()
        .astype(np.float32)
    )
    rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
    anim = Animation.from_rotations(
        "clip", 30, skel, rot, rng.normal(size=(t, 3)), binding_frame=None
    )
    rs = RendererState({"preset": "bench"}, {"w": rng.normal(size=(256, 256)).astype(np.float32)})
    return RiggedPointAsset(pc, skel, skin, [anim], rs)


def arrays_of(asset):
    a = asset.animations[0]
    return {
        "positions": asset.points.positions,
        "features": asset.points.features,
        "influence": asset.points.influence,
        "colors": asset.points.colors,
        "joint_indices": asset.skin.joint_indices,
        "joint_weights": asset.skin.joint_weights,
        "rotations": a.rotations,
        "translations": a.translations,
        "scales": a.scales,
        **{f"renderer_{k}": v for k, v in asset.renderer.weights.items()},
    }


def asset_from_arrays(d, ref):
    from rigpapr_io.asset import Animation, PointCloud, RendererState, RiggedPointAsset, Skin

    anim = Animation("clip", 30, d["rotations"], d["translations"], d["scales"])
    return RiggedPointAsset(
        PointCloud(d["positions"], d["features"], d["influence"], d["colors"]),
        ref.skeleton,
        Skin(d["joint_indices"], d["joint_weights"]),
        [anim],
        RendererState({}, {"w": d["renderer_w"]}),
    )


def rss_now():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_rss():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(op, n, path):
    """Runs one operation; prints JSON {seconds, base_rss, peak_rss}."""
    import rigpapr_io
    import rigpapr_io.asset  # noqa: F401  (imports torch: keep it out of the timed region)
    import rigpapr_io.gltf  # noqa: F401
    import rigpapr_io.usd  # noqa: F401

    if op.startswith("write"):
        asset = build_asset(n)
        fmt = op.split("_", 1)[1]
        kw = {"proxy": fmt == "glb_proxy"} if fmt.startswith("glb") else {}
        target = path
        if fmt == "numpy":
            arrs = arrays_of(asset)
            base = rss_now()
            t0 = time.perf_counter()
            Path(target).mkdir(parents=True, exist_ok=True)
            for k, v in arrs.items():
                np.save(Path(target) / f"{k}.npy", v)
        else:
            base = rss_now()
            t0 = time.perf_counter()
            rigpapr_io.save(asset, target, **kw)
        dt = time.perf_counter() - t0
    elif op.startswith("read"):
        fmt = op.split("_", 1)[1]
        ref = build_asset(
            10
        )  # the (tiny) skeleton for the numpy+asset baseline, built outside the timing
        base = rss_now()
        t0 = time.perf_counter()
        if fmt == "numpy":
            out = {p.stem: np.load(p) for p in Path(path).glob("*.npy")}
        elif (
            fmt == "numpy_asset"
        ):  # numpy.load plus building (and checking) the asset from the arrays
            out = {p.stem: np.load(p) for p in Path(path).glob("*.npy")}
            out = asset_from_arrays(out, ref)
        else:
            out = rigpapr_io.load(path)
        dt = time.perf_counter() - t0
    elif op == "lbs":
        from pxr import Gf, UsdSkel, Vt

        asset = build_asset(n)
        mats = asset.skinning_matrices(3)
        asset.pose(3)  # compile / warm up
        reps = 5
        t0 = time.perf_counter()
        for _ in range(reps):
            ours = asset.pose(3)
        ours_t = (time.perf_counter() - t0) / reps
        from rigpapr_io.lbs_numba import lbs_numpy

        t0 = time.perf_counter()
        for _ in range(reps):
            lbs_numpy(
                asset.points.positions, asset.skin.joint_indices, asset.skin.joint_weights, mats
            )
        lbs_t = (time.perf_counter() - t0) / reps
        xf = Vt.Matrix4dArray([Gf.Matrix4d(m.T.tolist()) for m in mats])
        ji = Vt.IntArray.FromNumpy(asset.skin.joint_indices.ravel())
        jw = Vt.FloatArray.FromNumpy(asset.skin.joint_weights.ravel())
        k = asset.skin.k
        ts = []
        for _ in range(reps):
            pts = Vt.Vec3fArray.FromNumpy(asset.points.positions)
            t0 = time.perf_counter()
            UsdSkel.SkinPointsLBS(Gf.Matrix4d(1), xf, ji, jw, k, pts)
            ts.append(time.perf_counter() - t0)
        usd_t = float(np.mean(ts))
        err = float(np.abs(np.asarray(pts) - ours).max())
        print(
            json.dumps(
                {"ours_s": ours_t, "ours_lbs_s": lbs_t, "usdskel_s": usd_t, "max_abs_diff": err}
            )
        )
        return
    print(json.dumps({"seconds": dt, "base_rss": base, "peak_rss": peak_rss()}))


def run_child(op, n, path):
    r = subprocess.run(
        [sys.executable, __file__, "--child", op, "--points", str(n), "--path", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        raise RuntimeError(f"{op} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--out", default=str(HERE / "io_results.md"))
    ap.add_argument("--child")
    ap.add_argument("--path")
    args = ap.parse_args()
    if args.child:
        return child(args.child, args.points, args.path)

    n = args.points
    import rigpapr_io  # noqa: F401

    with tempfile.TemporaryDirectory() as tmp:
        res = {}
        for fmt, suffix in (
            ("numpy", ""),
            ("usdc", ".usdc"),
            ("glb", ".glb"),
            ("glb_proxy", ".glb"),
        ):
            path = Path(tmp) / f"bench_{fmt}{suffix}"
            res[f"write_{fmt}"] = run_child(f"write_{fmt}", n, path)
            res[f"read_{fmt}"] = run_child(f"read_{fmt}", n, path)
            if fmt == "numpy":
                res["read_numpy_asset"] = run_child("read_numpy_asset", n, path)
            res[f"size_{fmt}"] = (
                sum(p.stat().st_size for p in path.rglob("*"))
                if path.is_dir()
                else path.stat().st_size
            )
            print(fmt, res[f"write_{fmt}"], res[f"read_{fmt}"], flush=True)
        res["lbs"] = run_child("lbs", n, "-")
        print(res["lbs"])
    arr_bytes = res["size_numpy"]
    w_np, r_np = res["write_numpy"]["seconds"], res["read_numpy"]["seconds"]

    def mem(r):
        return (r["peak_rss"] - r["base_rss"]) / arr_bytes

    rows = []
    for fmt, label, target in (
        ("usdc", ".usdc", 3.0),
        ("glb", ".glb (no proxy)", 2.0),
        ("glb_proxy", ".glb (proxy)", 2.0),
    ):
        w, r = res[f"write_{fmt}"], res[f"read_{fmt}"]
        rows.append(
            f"| {label} | {w['seconds']:.2f} s ({w['seconds'] / w_np:.2f}×) | {r['seconds']:.2f} s "
            f"({r['seconds'] / r_np:.2f}×) | ≤ {target:g}× | {res[f'size_{fmt}'] / 1e6:.0f} MB | "
            f"{mem(w):.2f}× / {mem(r):.2f}× |"
        )
    lbs = res["lbs"]
    machine = f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}"
    text = f"""# Interchange benchmark

Command: `python benchmarks/io_bench.py --points {n}` — {datetime.date.today().isoformat()}, {
        machine
    }.
Asset: {n:,} points, D = 32, K = 8, 64 joints, 40 frames (+ colours and a 256×256 renderer array).
Arrays' own bytes (numpy .npy files): {arr_bytes / 1e6:.0f} MB.
numpy baseline: write {w_np:.2f} s, read {
        r_np:.2f} s (read + building the checked asset from the arrays:
{
        res["read_numpy_asset"][
            "seconds"
        ]:.2f} s — the part of every reader's time that is the asset's own invariant checks).
Memory: peak RSS growth during the operation divided by the arrays' bytes (target ≤ 3×).

| format | write (× numpy.save) | read (× numpy.load) | target | file size | peak memory write / read |
|---|---|---|---|---|---|
{chr(10).join(rows)}

LBS throughput, `asset.pose` vs `UsdSkel.SkinPointsLBS` on the same {n:,} points, K = 8 (mean of 5):
`asset.pose` (FK + skinning matrices + LBS) {lbs["ours_s"] * 1e3:.1f} ms, its LBS alone
{lbs["ours_lbs_s"] * 1e3:.1f} ms,
UsdSkel (LBS given the matrices) {lbs["usdskel_s"] * 1e3:.1f} ms → **{
        lbs["usdskel_s"] / lbs["ours_s"]:.2f}×** UsdSkel's rate for the whole
`pose`, **{lbs["usdskel_s"] / lbs["ours_lbs_s"]:.2f}×** for the LBS alone (target ≥ 1×); max
|difference| {lbs["max_abs_diff"]:.2e}.
"""
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process(
        allocator=False
    )  # numba's threading layer as the CLI has it; memory figures of an untuned allocator
    main()
