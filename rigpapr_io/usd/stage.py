"""USD plumbing shared by the reader, the writer and the checks: importing usd-core, turning its
errors into FormatError, opening a stage as the file is on disk now."""

from __future__ import annotations

import contextlib
import re

from ..errors import FormatError


def require_pxr():
    """Import usd-core lazily (its import is slow and it is an optional dependency of the runtime)."""
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt  # noqa: F401
    except ImportError as exc:  # pragma: no cover - environment dependent
        raise ImportError(f"{exc}; the USD format needs usd-core (pip install usd-core)") from exc
    import pxr

    return pxr


@contextlib.contextmanager
def tf_errors_as_format_errors(path, action: str):
    """Turn USD's own error reporting (``pxr.Tf.ErrorException``) into a FormatError naming ``path``."""
    from pxr import Tf

    try:
        yield
    except Tf.ErrorException as exc:
        msgs = [
            " ".join(str(a.commentary).split()) for a in exc.args if getattr(a, "commentary", None)
        ]
        msgs = [re.sub(r"pxrInternal_v\d+_\d+_\d+__pxrReserved__::", "", m) for m in msgs] or [
            " ".join(str(exc).split())
        ]
        detail = msgs[0] if len(msgs) == 1 else f"{msgs[0]} ({msgs[-1]})"
        raise FormatError(path, f"USD could not {action}: {detail[:600]}") from None


def open_stage(path, warnings_out: list | None = None):
    """``Usd.Stage.Open`` that sees the file as it is on disk now: USD keeps layers in a registry by
    path, so a layer loaded before the file was replaced would be reused stale; a clean one is
    reloaded (an in-memory layer with unsaved edits is left alone, with a warning). Tf errors become
    FormatError naming ``path``."""
    from pxr import Sdf, Usd

    with tf_errors_as_format_errors(path, "open the file"):
        existing = Sdf.Layer.Find(str(path))
        if existing:
            if existing.dirty:
                if warnings_out is not None:
                    warnings_out.append(
                        "the file is open in this process with unsaved edits; reading those edits"
                    )
            else:
                existing.Reload(True)
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    if stage is None:
        raise FormatError(path, "USD could not open the file")
    return stage
