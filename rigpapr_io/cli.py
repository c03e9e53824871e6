"""The ``rigpapr`` command line: a thin, lazy dispatcher over the library.

Each verb lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; a verb's module is imported only when that verb is used,
so ``rigpapr info`` never pays for the renderer or the fit.

``rigpapr_io`` owns the verbs that read assets; ``rigpapr_fit.cli`` adds the verbs
that make them (and is the installed console script).
"""
from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Verb:
    module: str  # module with add_arguments(parser) and run(args)
    help: str


IO_VERBS: dict[str, Verb] = {
    "info": Verb("rigpapr_io.commands.info", "print counts, joint tree, clips, sizes and provenance of an asset"),
    "validate": Verb("rigpapr_io.commands.validate", "validate a .usd*/.gl* asset (official validators + numeric skinning checks)"),
    "convert": Verb("rigpapr_io.commands.convert", "convert an asset between .usdc/.usda/.usdz/.glb/.gltf"),
    "render": Verb("rigpapr_io.commands.render", "render an asset with its neural renderer from any camera, any frame or clip"),
    "view": Verb("rigpapr_io.commands.view", "open a local three.js page that plays a .glb asset"),
}


def main(argv: list[str] | None = None, verbs: dict[str, Verb] | None = None, prog: str = "rigpapr") -> int:
    from .errors import RigPaprError

    verbs = IO_VERBS if verbs is None else verbs
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: {prog} VERB [options]\n\nverbs:")
        for name, verb in verbs.items():
            print(f"  {name:<10} {verb.help}")
        print(f"\n'{prog} VERB --help' for a verb's options.")
        return 0 if argv else 2
    if argv[0] == "--version":
        from ._version import __version__

        print(__version__)
        return 0
    name = argv[0]
    if name not in verbs:
        print(f"{prog}: unknown verb '{name}' (known: {', '.join(verbs)})", file=sys.stderr)
        return 2
    from .process import tune_process

    tune_process()  # process-wide allocator / numba threading choices: here, never as a library side effect
    module = importlib.import_module(verbs[name].module)
    parser = argparse.ArgumentParser(prog=f"{prog} {name}", description=verbs[name].help)
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except RigPaprError as exc:
        print(f"{prog} {name}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{prog} {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
