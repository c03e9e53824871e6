"""Print the import graph of a package: each module and the modules of the same package it imports.

Every ``import`` statement counts, at module level or inside a function (a deferred import still ties
the two modules together). ``from P import name`` counts as an import of ``P.name`` where that is a
module, otherwise of ``P``. The parent packages Python imports on the way are not listed.

    python tools/import_graph.py [--package rigpapr_io] [--root .] [--cycles]

``--cycles`` prints the import circles (strongly connected components of two or more modules, or a
module importing itself) instead, one line each, and exits 1 when there is one.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path


def package_modules(root: Path, package: str) -> dict[str, Path]:
    """Module name -> source file for every ``.py`` file below ``root/package``."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``module`` (source at ``path``) imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            src = (
                _resolve(module, is_package, node.level, node.module) if node.level else node.module
            )
            for a in node.names:
                sub = f"{src}.{a.name}"
                names.append(sub if sub in known else src)
        for name in names:
            # ``import a.b.c`` binds ``a`` but imports ``a.b.c``: keep the deepest known module
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
            elif name == module and isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(name)
    return found


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    mods = package_modules(root, package)
    return {m: imports_of(m, p, set(mods)) for m, p in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module, or with a self-edge (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(module, package) pairs where a module imports a package that contains it."""
    return sorted((m, t) for m, ts in graph.items() for t in ts if m.startswith(t + "."))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--package", default="rigpapr_io")
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument(
        "--cycles",
        action="store_true",
        help="print import circles and upward imports; exit 1 if any",
    )
    args = ap.parse_args(argv)
    graph = import_graph(args.root, args.package)
    if args.cycles:
        bad = cycles(graph)
        for comp in bad:
            print("cycle: " + " <-> ".join(comp))
        up = upward_imports(graph)
        for m, t in up:
            print(f"upward: {m} -> {t}")
        return 1 if bad or up else 0
    strip = args.package + "."
    for m in sorted(graph):
        short = m[len(strip) :] if m.startswith(strip) else m
        deps = ", ".join(sorted(d[len(strip) :] if d.startswith(strip) else d for d in graph[m]))
        print(f"{short or m} -> {deps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
