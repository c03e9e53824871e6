"""The house's shape: rigpapr_io has no import circle, no module imports a package above it, and
nothing in rigpapr_io imports rigpapr_fit (the dependency runs one way). tools/import_graph.py
builds the graph; its cycle finder is itself checked on a package with a known circle."""

from __future__ import annotations

import ast

from testkit import ROOT, load_file_module


def _graph_tool():
    return load_file_module(ROOT / "tools" / "import_graph.py", "import_graph")


def test_the_cycle_finder_finds_a_known_circle_and_an_upward_import(tmp_path):
    g = _graph_tool()
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .a import x\n")
    (pkg / "a.py").write_text("x = 1\ndef f():\n    from .b import y\n")  # a deferred import counts
    (pkg / "b.py").write_text("from . import c\ny = 2\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "d.py").write_text("from .. import a\nfrom pkg import x\n")
    graph = g.import_graph(tmp_path, "pkg")
    assert graph["pkg.b"] == {"pkg.c"} and graph["pkg.sub.d"] == {"pkg.a", "pkg"}
    assert g.cycles(graph) == [["pkg.a", "pkg.b", "pkg.c"]]
    assert g.upward_imports(graph) == [("pkg.sub.d", "pkg")]


def test_rigpapr_io_has_no_import_circle_and_no_upward_import():
    g = _graph_tool()
    graph = g.import_graph(ROOT, "rigpapr_io")
    assert {"rigpapr_io.gltf.read", "rigpapr_io.usd.check", "rigpapr_io.asset"} <= set(graph)
    assert g.cycles(graph) == []
    assert g.upward_imports(graph) == []


def test_rigpapr_io_never_imports_rigpapr_fit():
    bad = []
    for path in sorted((ROOT / "rigpapr_io").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mods = [node.module or ""]
            bad += [
                f"{path.relative_to(ROOT)}:{node.lineno}: {m}"
                for m in mods
                if m.split(".")[0] == "rigpapr_fit"
            ]
        if 'import_module("rigpapr_fit' in path.read_text(encoding="utf-8"):
            bad.append(f"{path.relative_to(ROOT)}: import_module of rigpapr_fit")
    assert not bad, bad
