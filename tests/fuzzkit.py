"""Seeded mutation fuzzing of the asset readers (used by tests/io/test_fuzz_readers.py and
benchmarks/fuzz_bench.py).

Seeds are small files written by the project's own writers (a rigpapr .gltf with an embedded buffer,
the same asset as .glb and as .usda) and the repository's SimpleSkin.gltf (an ordinary skinned
mesh). Each case applies one mutation -- a JSON field of the glTF replaced by a hostile value or
removed, bytes of a .glb flipped / truncated / a length rewritten, a value or array of the .usda
replaced -- writes the file and hands it to ``rigpapr_io.load`` and, when that succeeds, to the
format's ``validate`` (without the external validators: the project's own checks). An outcome is
``ok`` (read and checked), ``refused`` (a ``RigPaprError``) or ``crashed`` (any other exception).
Hangs are excluded by construction (only regular files of bounded size are read, and every
declared size is checked against the file before allocating); each case runs in-process.
"""

from __future__ import annotations

import base64
import copy
import json
import re
import resource
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HOSTILE = [
    None,
    True,
    False,
    0,
    -1,
    1,
    3,
    -16,
    2**31,
    2**63,
    -(2**63),
    2**64 + 1,
    3_000_000_000,
    1e308,
    -0.5,
    0.5,
    float("nan"),
    float("inf"),
    "",
    "x",
    "../../../etc/passwd",
    "/dev/zero",
    "%2e%2e/%2e%2e/secret",
    "http://example.invalid/a.bin",
    [],
    [0],
    [1, 2, 3],
    [0.0, 0.0, 0.0],
    [[1]],
    {},
    {"a": 1},
    [None],
    [-16, -8],
    [2**62, 2**62],
    "data:application/octet-stream;base64,AAAA",
    "object",
    "|O",
    "<f8",
    "<U4",
]

KINDS = ("gltf_json", "rigpapr_json", "glb_bytes", "usda_attr")


@dataclass
class Case:
    kind: str
    description: str
    outcome: str = ""
    error: str = ""
    seconds: float = 0.0


@dataclass
class FuzzResult:
    cases: list = field(default_factory=list)
    peak_rss_mb: float = 0.0
    start_rss_mb: float = 0.0

    def counts(self, kind: str | None = None) -> Counter:
        return Counter(c.outcome for c in self.cases if kind is None or c.kind == kind)

    def crashed(self) -> list:
        return [c for c in self.cases if c.outcome == "crashed"]

    def table(self) -> str:
        rows = [
            "| input | cases | read ok | refused cleanly | crashed | hung | slowest case (s) |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for k in KINDS + (None,):
            cs = [c for c in self.cases if k is None or c.kind == k]
            if not cs:
                continue
            n = Counter(c.outcome for c in cs)
            rows.append(
                f"| {k or '**all**'} | {len(cs)} | {n['ok']} | {n['refused']} | {n['crashed']} | 0 | "
                f"{max(c.seconds for c in cs):.2f} |"
            )
        rows.append(
            f"\nPeak resident memory of the process: {self.peak_rss_mb:.0f} MB "
            f"({self.start_rss_mb:.0f} MB before the first case)."
        )
        return "\n".join(rows)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ----------------------------------------------------------------------------- seeds
def write_seeds(folder: Path) -> dict:
    """The seed files (bytes / text / JSON documents) the mutations start from."""
    import rigpapr_io
    from rigpapr_io.synthetic import random_asset

    from testkit import SIMPLE_SKIN

    folder.mkdir(parents=True, exist_ok=True)
    a = random_asset(n=24, k=2, b=4, frames=3, clips=1, d=4, seed=5)
    rigpapr_io.save(a, folder / "seed.gltf", gltf_buffer="embed", proxy=False)
    rigpapr_io.save(a, folder / "seed.glb", proxy=False)
    rigpapr_io.save(a, folder / "seed.usda")
    return {
        "rigpapr_json": json.loads((folder / "seed.gltf").read_text()),
        "gltf_json": _embed_buffers(SIMPLE_SKIN),
        "glb_bytes": (folder / "seed.glb").read_bytes(),
        "usda_attr": (folder / "seed.usda").read_text(),
    }


def _embed_buffers(path: Path) -> dict:
    doc = json.loads(Path(path).read_text())
    for b in doc.get("buffers", []):
        if "uri" in b and not b["uri"].startswith("data:"):
            data = (Path(path).parent / b["uri"]).read_bytes()
            b["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    return doc


# ----------------------------------------------------------------------------- mutations
def _paths(obj, prefix=()):
    """Every (path, value) in a JSON document, containers included."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == "uri" and isinstance(v, str) and v.startswith("data:") and len(v) > 200:
                yield (
                    prefix + (k,),
                    v,
                )  # the big payload itself is not walked character by character
                continue
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _hostile(rng, old):
    r = rng.random()
    if r < 0.08:
        depth = int(rng.integers(50, 5000))
        return json.loads("[" * depth + "]" * depth) if depth < 900 else "[" * depth  # deep nesting
    if r < 0.16 and isinstance(old, list) and old:
        return old[: int(rng.integers(0, len(old)))]  # shortened array
    if r < 0.22 and isinstance(old, (int, float)) and not isinstance(old, bool):
        return type(old)(-old) if old else -1
    return copy.deepcopy(HOSTILE[int(rng.integers(len(HOSTILE)))])


def mutate_json(doc: dict, rng) -> tuple[dict, str]:
    doc = copy.deepcopy(doc)
    paths = [p for p, _ in _paths(doc) if p]
    p = paths[int(rng.integers(len(paths)))]
    parent = doc
    for k in p[:-1]:
        parent = parent[k]
    old = parent[p[-1]]
    if rng.random() < 0.12 and isinstance(parent, dict):
        del parent[p[-1]]
        return doc, f"del {'/'.join(map(str, p))}"
    new = _hostile(rng, old)
    parent[p[-1]] = new
    shown = repr(new) if len(repr(new)) < 40 else repr(new)[:37] + "..."
    return doc, f"{'/'.join(map(str, p))} = {shown}"


def mutate_glb(raw: bytes, rng) -> tuple[bytes, str]:
    b = bytearray(raw)
    r = rng.random()
    if r < 0.2:
        n = int(rng.integers(0, len(b)))
        return bytes(b[:n]), f"truncated to {n} bytes"
    if r < 0.45:  # a length field rewritten: total, JSON chunk, BIN chunk
        json_len = int.from_bytes(b[12:16], "little")
        at = [8, 12, 20 + json_len][int(rng.integers(3))]
        v = int([0, 1, 3, 0x7FFFFFFF, 0xFFFFFFFF, len(b) * 2, len(b) - 4][int(rng.integers(7))])
        if at + 4 <= len(b):
            b[at : at + 4] = (v & 0xFFFFFFFF).to_bytes(4, "little")
        return bytes(b), f"u32 at {at} = {v}"
    k = int(rng.integers(1, 16))
    where = rng.integers(0, len(b), size=k)
    for i in where:
        b[int(i)] = int(rng.integers(256))
    return bytes(b), f"{k} random bytes"


_USDA_VALUE = re.compile(r"(=\s*)(\[[^\[\]]*\]|\([^()]*\)|-?[0-9][0-9.e+-]*|\"[^\"]*\")")


def mutate_usda(text: str, rng) -> tuple[str, str]:
    spots = [m for m in _USDA_VALUE.finditer(text)]
    m = spots[int(rng.integers(len(spots)))]
    old = m.group(2)
    choices = [
        "-16",
        "1000000000",
        "99999999999999999999",
        "nan",
        "inf",
        "-1",
        "0",
        "[]",
        "[-16, -8]",
        "[9223372036854775807, 2]",
        '"x"',
        "[1, 2, 3]",
        "(1, 2)",
        '"[-16, -8]"',
        '"float64"',
        '"object"',
        '"{\\"a\\": [}"',
    ]
    if old.startswith("[") and "," in old and rng.random() < 0.35:
        items = old[1:-1].split(",")
        new = "[" + ",".join(items[: int(rng.integers(0, len(items)))]) + "]"  # a shorter array
    else:
        new = choices[int(rng.integers(len(choices)))]
    line = text.count("\n", 0, m.start()) + 1
    return text[: m.start(2)] + new + text[m.end(2) :], f"line {line}: {old[:30]} -> {new}"


# ----------------------------------------------------------------------------- running
def run_case(path: Path) -> tuple[str, str]:
    import warnings

    with (
        warnings.catch_warnings()
    ):  # readers warn about what they repair; the outcome is what counts here
        warnings.simplefilter("ignore")
        return _run_case(path)


def _run_case(path: Path) -> tuple[str, str]:
    import rigpapr_io
    from rigpapr_io.errors import RigPaprError

    try:
        from rigpapr_io.untrusted import ReaderBug
    except (
        ImportError
    ):  # a version of the project before the guard (benchmarks/fuzz_bench.py --before)

        class ReaderBug(Exception):
            pass

    try:
        rigpapr_io.load(path)
        if path.suffix in (".gltf", ".glb"):
            from rigpapr_io.gltf import validate

            validate(path, khronos=False)
        else:
            from rigpapr_io.usd import validate

            validate(path, usd_validators=False)
        return "ok", ""
    except ReaderBug as exc:  # the last-resort guard caught it: still a crash for the fuzzer
        return "crashed", f"ReaderBug: {exc}"[:300]
    except RigPaprError as exc:
        return "refused", str(exc)[:300]
    except RecursionError as exc:
        return "crashed", f"RecursionError: {exc}"[:300]
    except Exception as exc:  # noqa: BLE001 -- what the fuzzer is for
        import traceback

        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return "crashed", f"{type(exc).__name__}: {exc} at {Path(tb.filename).name}:{tb.lineno}"[
            :300
        ]


def fuzz(n: int, seed: int, folder: Path, kinds=KINDS) -> FuzzResult:
    """``n`` cases (split evenly over ``kinds``), deterministic for a given ``seed``."""
    folder = Path(folder)
    seeds = write_seeds(folder / "seeds")
    rng = np.random.default_rng(seed)
    res = FuzzResult(start_rss_mb=_rss_mb())
    work = folder / "cases"
    work.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        kind = kinds[i % len(kinds)]
        if kind in ("gltf_json", "rigpapr_json"):
            doc, desc = mutate_json(seeds[kind], rng)
            p = work / f"case{i % 7}.gltf"
            try:
                p.write_text(json.dumps(doc))
            except (ValueError, RecursionError):
                p.write_text(
                    json.dumps(seeds[kind])[:-1] + ', "deep": ' + "[" * 100000 + "]" * 100000 + "}"
                )
        elif kind == "glb_bytes":
            raw, desc = mutate_glb(seeds[kind], rng)
            p = work / f"case{i % 7}.glb"
            p.write_bytes(raw)
        else:
            text, desc = mutate_usda(seeds[kind], rng)
            p = work / f"case{i % 7}.usda"
            p.write_text(text)
        t0 = time.perf_counter()
        outcome, err = run_case(p)
        res.cases.append(Case(kind, desc, outcome, err, time.perf_counter() - t0))
    res.peak_rss_mb = _rss_mb()
    return res
