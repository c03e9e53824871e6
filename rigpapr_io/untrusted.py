"""Reading files one did not write: only regular files of a bounded size are opened.

Every reader of a user-given path calls :func:`check_regular_file` first (the format dispatch in
``rigpapr_io.formats`` does it for every asset), so a FIFO, a device such as the zero device, a
directory or a socket is refused at once instead of blocking or reading without end.

Limits are documented settings of :class:`ReadLimits`; the defaults can be overridden per call or
with environment variables (``RIGPAPR_MAX_FILE_BYTES``).
"""
from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

from .errors import FormatError


@dataclass(frozen=True)
class ReadLimits:
    """Upper bounds a reader checks before it opens or allocates anything."""

    max_file_bytes: int = 16 << 30
    """Largest file read, in bytes (default 16 GiB); env ``RIGPAPR_MAX_FILE_BYTES``."""

    @classmethod
    def from_env(cls, environ=None) -> "ReadLimits":
        env = os.environ if environ is None else environ
        kw = {}
        for name, var in (("max_file_bytes", "RIGPAPR_MAX_FILE_BYTES"),):
            if env.get(var):
                try:
                    kw[name] = int(env[var])
                except ValueError:
                    raise FormatError(var, f"expected an integer number of bytes, got {env[var]!r}") from None
        return cls(**kw)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_regular_file(path, what: str = "file", limits: ReadLimits | None = None) -> int:
    """The size in bytes of ``path`` when it is a regular file (symlinks followed) no larger than
    ``limits.max_file_bytes``; FormatError naming the file and what it is otherwise. Never opens it."""
    path = Path(path)
    limits = ReadLimits.from_env() if limits is None else limits
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FormatError(path, f"{what} does not exist") from None
    except OSError as exc:
        raise FormatError(path, f"cannot stat the {what}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise FormatError(path, f"expected a regular file as the {what}, found {_kind(st.st_mode)}")
    if st.st_size > limits.max_file_bytes:
        raise FormatError(path, f"the {what} is {st.st_size} bytes, more than the limit of {limits.max_file_bytes} "
                                "(ReadLimits.max_file_bytes, env RIGPAPR_MAX_FILE_BYTES)")
    return st.st_size
