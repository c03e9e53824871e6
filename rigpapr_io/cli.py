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
    "info": Verb(
        "rigpapr_io.commands.info",
        "print counts, joint tree, clips, sizes and provenance of an asset",
    ),
    "validate": Verb(
        "rigpapr_io.commands.validate",
        "validate a .usd*/.gl* asset (official validators + numeric skinning checks)",
    ),
    "convert": Verb(
        "rigpapr_io.commands.convert", "convert an asset between .usdc/.usda/.usdz/.glb/.gltf"
    ),
    "render": Verb(
        "rigpapr_io.commands.render",
        "render an asset with its neural renderer from any camera, any frame or clip",
    ),
    "view": Verb("rigpapr_io.commands.view", "open a local three.js page that plays a .glb asset"),
}


EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_PIPE = 0, 1, 2, 3, 130, 141
"""Exit statuses of every verb (docs/errors.md): 0 ok/valid; 1 invalid, refused or failed (one line on
stderr naming the file and field); 2 usage error; 3 internal error (a bug: one line, the traceback
only with RIGPAPR_TRACEBACK=1); 130 interrupted (SIGINT/SIGTERM); 141 stdout closed early (``| head``)."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush cannot fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def _sigterm_interrupts():
    """While a verb runs, SIGTERM raises KeyboardInterrupt like Ctrl-C, so writes clean up after themselves
    and the verb exits with 130. Returns the previous handler (None outside the main thread)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def main(
    argv: list[str] | None = None, verbs: dict[str, Verb] | None = None, prog: str = "rigpapr"
) -> int:
    from .errors import RigPaprError

    verbs = IO_VERBS if verbs is None else verbs
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: {prog} VERB [options]\n\nverbs:")
        for name, verb in verbs.items():
            print(f"  {name:<10} {verb.help}")
        print(f"\n'{prog} VERB --help' for a verb's options.")
        return EXIT_OK if argv else EXIT_USAGE
    if argv[0] == "--version":
        from ._version import __version__

        print(__version__)
        return EXIT_OK
    name = argv[0]
    if name not in verbs:
        print(f"{prog}: unknown verb '{name}' (known: {', '.join(verbs)})", file=sys.stderr)
        return EXIT_USAGE
    from .process import tune_process

    tune_process()  # process-wide allocator / numba threading choices: here, never as a library side effect
    module = importlib.import_module(verbs[name].module)
    parser = argparse.ArgumentParser(prog=f"{prog} {name}", description=verbs[name].help)
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])  # a usage error exits with 2
    where = f"{prog} {name}"
    old_term = _sigterm_interrupts()
    try:
        code = int(module.run(args) or 0)
        sys.stdout.flush()
        return code
    except RigPaprError as exc:
        print(f"{where}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_PIPE
    except OSError as exc:  # a file the verb could not read or write, named by the OS error
        what = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"{where}: error: {what}{exc.strerror or _one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except MemoryError:
        print(f"{where}: error: out of memory", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # noqa: BLE001 -- the contract: no traceback escapes a verb
        import os

        if os.environ.get("RIGPAPR_TRACEBACK") == "1":
            import traceback

            traceback.print_exc()
        print(
            f"{where}: internal error (a bug; RIGPAPR_TRACEBACK=1 shows where): "
            f"{type(exc).__name__}: {_one_line(exc)[:500]}",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    finally:
        if old_term is not None:
            import signal

            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
