"""Fuzz the asset readers and write the table of outcomes (benchmarks/fuzz_results.md).

    PYTHONPATH=. python benchmarks/fuzz_bench.py --cases 4000 --seed 20261220

Each case is one mutation of a seed file (tests/fuzzkit.py describes them) read with
``rigpapr_io.load`` and checked with the format's own validation, in this process. Outcomes: read
ok, refused cleanly (a RigPaprError naming the file), crashed (anything else), hung (none by
construction: only regular files of bounded size are read and declared sizes are checked before
allocating; the slowest case is reported instead). Memory: the process's peak resident size.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fuzzkit import fuzz  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=4000, help="number of mutations (default 4000)")
    p.add_argument("--seed", type=int, default=20261220, help="random seed (default 20261220)")
    p.add_argument(
        "--out", default=str(ROOT / "benchmarks" / "fuzz_results.md"), help="the table's file"
    )
    p.add_argument(
        "--machine",
        default=f"{platform.machine()}, {platform.system()}",
        help="machine description",
    )
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = fuzz(args.cases, args.seed, Path(tmp))
        wall = time.perf_counter() - t0
    crashed = res.crashed()
    text = [
        "# Reader fuzzing",
        "",
        f"`PYTHONPATH=. python benchmarks/fuzz_bench.py --cases {args.cases} --seed {args.seed}` "
        f"({date.today().isoformat()}, {args.machine}; {wall:.0f} s in all).",
        "",
        "One mutation per case of a seed file written by the project (tests/fuzzkit.py), read with "
        "`rigpapr_io.load` and checked with the format's validation (its own checks, external validators "
        "off). The default test suite runs 1,000 such cases (tests/io/test_fuzz_readers.py).",
        "",
        res.table(),
        "",
    ]
    if crashed:
        text += (
            ["## Crashes", ""]
            + [f"- {c.kind}: `{c.description}`: {c.error}" for c in crashed[:50]]
            + [""]
        )
    Path(args.out).write_text("\n".join(text))
    print("\n".join(text))
    return 1 if crashed else 0


if __name__ == "__main__":
    raise SystemExit(main())
