"""``rigpapr batch MANIFEST``: run every subject of a TOML manifest through its stages.

    rigpapr batch subjects.toml [--out DIR] [--engine local|ray] [--workers N] [--threads T]
                  [--retries R] [--ray-address auto|ray://host:port] [--device cpu|cuda] [--check]

Exit status: 0 when every subject finished, 1 when the manifest is refused or a subject failed, 130 when
interrupted (run the same command again to continue).
"""

from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument(
        "manifest",
        help="the batch manifest (TOML; schemas/batch_manifest.schema.json, docs/batch.md)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="output folder (default: the manifest's [batch] out); may be a "
        "shared filesystem path that every Ray node sees",
    )
    p.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help="local: worker processes on this machine (default); ray: tasks on a Ray cluster",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: the cores divided by --threads); with --engine ray and "
        "no --ray-address, the CPUs of the local Ray instance it starts",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads per worker (default: the manifest's, else 1)",
    )
    p.add_argument(
        "--retries",
        type=int,
        default=None,
        help="re-runs of a task whose worker died (default: the manifest's, else 2)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="an existing Ray cluster: 'auto' (started with `ray start`) or ray://host:port; "
        "default: ray.init() on this machine",
    )
    p.add_argument(
        "--device",
        default=None,
        help="torch device of every stage (default: cuda for stages that "
        "ask for GPUs in [batch.resources], else the stage's default)",
    )
    p.add_argument(
        "--check", action="store_true", help="check the manifest and print the plan, run nothing"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")


def run(args) -> int:
    from pathlib import Path

    from .manifest import load_manifest
    from .runner import run_batch
    from .stages import stage_keys
    from .state import read_state

    m = load_manifest(args.manifest)
    if args.ray_address and args.engine != "ray":
        from rigpapr_io.errors import InputError

        raise InputError("--ray-address needs --engine ray")
    if args.check:
        out = Path(args.out).resolve() if args.out else (Path(m.out) if m.out else None)
        for s in m.subjects:
            keys = stage_keys(s)
            st = read_state(out / s.name) if out else None
            marks = [
                f"{stg}{'*' if st and st.done(stg, keys[stg], out / s.name) else ''}"
                for stg in s.stages
            ]
            print(f"{s.name}: {' '.join(marks)}")
        print(f"{len(m.subjects)} subjects; * = already done" + (f" in {out}" if out else ""))
        return 0
    res = run_batch(
        m,
        args.out,
        engine=args.engine,
        workers=args.workers,
        threads=args.threads,
        retries=args.retries,
        ray_address=args.ray_address,
        device=args.device,
        progress=not args.quiet,
    )
    print(res.paths["md"].read_text())
    print(
        f"summary: {res.paths['md']}, {res.paths['csv']}, {res.paths['json']}; log: {res.paths['log']}"
    )
    if res.interrupted:
        print("rigpapr batch: interrupted; run the same command again to continue")
        return 130
    return 0 if res.ok else 1
