"""Batch throughput: 1, 2 and 4 small subjects run one by one (``rigpapr rig`` + ``rigpapr fit`` per subject, as a
user would type them) against ``rigpapr batch`` on the local engine (1 worker x 1 thread, 1 worker x 2 threads,
2 workers x 1 thread) and on a local Ray instance (``ray.init(num_cpus=2)``, 2 concurrent tasks); plus the Ray
engine's cost per task (empty Ray tasks, and the batch's own difference to the local engine).

The one-by-one runs use 1 thread as the batch's workers do (on a CPU shared with other jobs 2 threads were far
slower: OpenMP's barriers spin when the cores are oversubscribed). A small subject is the bundled
Fox (its ready cloud, video, masks, depth and ground-truth tracks) fitted on its
first 3 frames with a few iterations (``FIT_SET``), seeds 0..N-1 so the subjects differ; stages rig + fit.

    python benchmarks/batch_bench.py [--out out/batch_bench] [--counts 1 2 4] [--configs ...]

Prints a Markdown table and writes ``results.json`` in --out (benchmarks/batch_results.md holds a run).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOX = ROOT / "samples" / "fox"
FIT_SET = [
    "max_frames=3",
    "phase1.iterations=6",
    "phase1.sweep_back_iterations=0",
    "phase2.iterations=6",
    "write_preview=false",
]
CONFIGS = ("one_by_one", "local_w1_t1", "local_w1_t2", "local_w2_t1", "ray_2cpu")


def manifest(path: Path, n: int) -> Path:
    subs = []
    for i in range(n):
        subs.append(
            f'[[subject]]\nname = "fox_{i:02d}"\ncloud = "{FOX / "cloud.usdc"}"\n'
            f'video = "{FOX / "video" / "frames"}"\ncamera = "{FOX / "video" / "camera.json"}"\n'
            f'masks = "{FOX / "video" / "masks"}"\ndepth = "{FOX / "video" / "depth"}"\n'
            f'tracks = "{FOX / "gt" / "tracks.npz"}"\n[subject.options.fit]\nset = ["seed={i}"]\n'
        )
    path.write_text(
        '[defaults]\nstages = ["rig", "fit"]\n[defaults.options.fit]\n'
        f"set = {json.dumps(FIT_SET)}\n\n" + "\n".join(subs)
    )
    return path


def one_by_one(out: Path, n: int, threads: int = 1) -> float:
    """rigpapr rig + rigpapr fit for each subject in turn, at ``threads`` torch/OpenMP threads."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "OMP_NUM_THREADS": str(threads),
        "NUMBA_NUM_THREADS": str(threads),
    }
    cli = [sys.executable, "-m", "rigpapr_fit.cli"]
    v = FOX / "video"
    t0 = time.perf_counter()
    for i in range(n):
        d = out / f"fox_{i:02d}"
        subprocess.run(
            cli + ["rig", str(FOX / "cloud.usdc"), "--out", str(d / "rig.glb"), "--quiet"],
            check=True,
            env=env,
            stdout=subprocess.DEVNULL,
        )
        sets = sum((["--set", s] for s in FIT_SET + [f"seed={i}"]), [])
        subprocess.run(
            cli
            + [
                "fit",
                "--cloud",
                str(FOX / "cloud.usdc"),
                "--rig",
                str(d / "rig.glb"),
                "--video",
                str(v / "frames"),
                "--camera",
                str(v / "camera.json"),
                "--masks",
                str(v / "masks"),
                "--depth",
                str(v / "depth"),
                "--tracks",
                str(FOX / "gt" / "tracks.npz"),
                "--out",
                str(d / "fit"),
                "--quiet",
                "--threads",
                str(threads),
            ]
            + sets,
            check=True,
            env=env,
            stdout=subprocess.DEVNULL,
        )
    return time.perf_counter() - t0


def ray_task_overhead(n: int = 200) -> dict:
    import ray

    @ray.remote(num_cpus=1)
    def noop(x):
        return x

    ray.get(noop.remote(0))  # a worker is up
    t0 = time.perf_counter()
    for i in range(n):
        ray.get(noop.remote(i))
    seq = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    ray.get([noop.remote(i) for i in range(n)])
    par = (time.perf_counter() - t0) / n
    return {"noop_round_trip_ms": 1e3 * seq, "noop_throughput_ms_per_task": 1e3 * par}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default="out/batch_bench")
    ap.add_argument("--counts", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from rigpapr_fit.batch import run_batch

    out = Path(args.out).resolve()
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    rows, extra = [], {}
    ray_started = 0.0
    for cfg in args.configs:
        if cfg == "ray_2cpu":
            import ray

            t0 = time.perf_counter()
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
            ray_started = time.perf_counter() - t0
            extra["ray_init_s"] = ray_started
        for n in args.counts:
            d = out / f"{cfg}_{n}"
            m = manifest(out / f"m_{n}.toml", n)
            if cfg == "one_by_one":
                wall, tasks, cpu = one_by_one(d, n), 2 * n, None
            else:
                kw = dict(
                    local_w1_t1=dict(engine="local", workers=1, threads=1),
                    local_w1_t2=dict(engine="local", workers=1, threads=2),
                    local_w2_t1=dict(engine="local", workers=2, threads=1),
                    ray_2cpu=dict(engine="ray", threads=1),
                )[cfg]
                res = run_batch(m, d, progress=False, **kw)
                assert res.ok, [(r.subject, r.error) for r in res.rows]
                wall, tasks = res.wall_seconds, res.tasks_run
                cpu = sum(r.seconds for r in res.rows) / n  # stage wall time per subject
            rows.append(
                {
                    "config": cfg,
                    "subjects": n,
                    "wall_s": wall,
                    "subjects_per_min": 60 * n / wall,
                    "tasks": tasks,
                    "stage_s_per_subject": cpu,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
        if cfg == "ray_2cpu":
            extra.update(ray_task_overhead())
            ray.shutdown()
    (out / "results.json").write_text(json.dumps({"rows": rows, **extra}, indent=2))
    print(
        "\n| config | subjects | wall (s) | subjects / min | stage time per subject (s) |\n|---|---|---|---|---|"
    )
    for r in rows:
        c = "—" if r["stage_s_per_subject"] is None else f"{r['stage_s_per_subject']:.1f}"
        print(
            f"| {r['config']} | {r['subjects']} | {r['wall_s']:.1f} | {r['subjects_per_min']:.2f} | {c} |"
        )
    print("\n" + json.dumps(extra))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
