"""Atomic writes: a file is written under a temporary name beside its target and renamed into place,
so a crash, a full disk or an error never leaves a half-written target; the previous file survives.

Temporary files are named ``.<target name>.rigpapr-partial.<pid>.<random><suffix>``. A process
killed mid-write (kill -9) cannot remove its own, so the next write to the same target removes every
such file of that target whose writing process is no longer running (a live concurrent writer's
file is left alone).

Failures to write (no space left, a read-only folder, a path under a file, a target that is a
directory) raise ``FormatError`` naming the target.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from .errors import FormatError

PARTIAL = "rigpapr-partial"
"""The marker in every temporary file name this module creates."""


def partial_prefix(path) -> str:
    """The name prefix of this process's temporary files for target ``path``."""
    return f".{Path(path).name}.{PARTIAL}.{os.getpid()}."


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def remove_stale_partials(path) -> list[Path]:
    """Remove the temporary files (or folders) left for target ``path`` by writers that no longer run;
    returns what was removed."""
    path = Path(path)
    pat = re.compile(re.escape(f".{path.name}.{PARTIAL}.") + r"(\d+)\.")
    removed = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for e in entries:
        m = pat.match(e.name)
        if m is None or _pid_alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            removed.append(Path(e.path))
    return removed


def _prepare_target(path: Path) -> None:
    if path.is_dir():
        raise FormatError(path, "cannot write the file: the target is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise FormatError(
            path, "cannot write the file: a part of its folder path is a file, not a folder"
        ) from None
    except OSError as exc:
        raise FormatError(path, f"cannot create its folder: {exc.strerror or exc}") from None
    remove_stale_partials(path)


def _write_error(path: Path, exc: OSError) -> FormatError:
    return FormatError(
        path, f"cannot write the file: {exc.strerror or exc} (a previous file there is unchanged)"
    )


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success,
    delete it on any exception (an OSError becomes a FormatError naming ``path``). ``suffix``
    defaults to the target's (writers that pick the format by suffix, like USD, need it)."""
    path = Path(path)
    _prepare_target(path)
    suffix = path.suffix if suffix is None else suffix
    try:
        fd, tmp = tempfile.mkstemp(prefix=partial_prefix(path), suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from None
    os.close(fd)
    os.unlink(tmp)  # let the writer create it (USD refuses to CreateNew over an existing file)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise _write_error(path, exc) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def partial_dir(path):
    """A temporary folder beside target ``path`` (named like the temporary files, so a killed
    writer's folder is removed by the next write), removed on exit."""
    path = Path(path)
    _prepare_target(path)
    try:
        d = tempfile.mkdtemp(prefix=partial_prefix(path) + "d.", dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from None
    try:
        yield Path(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)


def atomic_write_bytes(path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))
