"""Reading files one did not write: only regular files of a bounded size are opened.

Every reader of a user-given path calls :func:`check_regular_file` first (the format dispatch in
``rigpapr_io.formats`` does it for every asset), so a FIFO, a device such as the zero device, a
directory or a socket is refused at once instead of blocking or reading without end.

Limits are documented settings of :class:`ReadLimits`; the defaults can be overridden per call or
with environment variables (``RIGPAPR_MAX_FILE_BYTES``).
"""

from __future__ import annotations

import contextlib
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from .errors import FormatError, RigPaprError


class ReaderBug(FormatError):
    """A reader met a structure it does not check for and failed with a Python exception: the file is
    refused (it names the file and the exception), and the reader has a bug to fix."""


@contextlib.contextmanager
def reader_guard(path):
    """Around a reader: any exception that is not a RigPaprError (a structure no check caught, deep
    nesting, memory) is refused as a FormatError (``ReaderBug`` for a Python error) naming ``path``, so a
    caller never sees a traceback from a file's content."""
    try:
        yield
    except RigPaprError:
        raise
    except RecursionError:
        raise FormatError(path, "nested too deeply to read") from None
    except MemoryError:
        raise FormatError(
            path, "out of memory while reading (a size the limits did not catch)"
        ) from None
    except Exception as exc:  # noqa: BLE001 -- the point of the guard
        import traceback

        tb = traceback.extract_tb(exc.__traceback__)
        at = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
        raise ReaderBug(
            path, f"the reader failed on an unexpected structure ({type(exc).__name__}: {exc}{at})"
        ) from None


@dataclass(frozen=True)
class ReadLimits:
    """Upper bounds a reader checks before it opens or allocates anything, and what a file may refer to.

    Defaults come from the environment variables named below when they are set (``from_env``)."""

    max_file_bytes: int = 16 << 30
    """Largest file read, in bytes (default 16 GiB); env ``RIGPAPR_MAX_FILE_BYTES``."""
    max_image_pixels: int = 8192 * 8192
    """Largest texture decoded, in pixels (width x height, default 8192 x 8192); checked from the image
    header before decoding; env ``RIGPAPR_MAX_IMAGE_PIXELS``."""
    max_unbacked_bytes: int = 256 << 20
    """Largest array a file may declare without the bytes behind it (a glTF accessor with no bufferView is
    all zeros; a USD clip expands its samples to numFrames), in bytes (default 256 MiB);
    env ``RIGPAPR_MAX_UNBACKED_BYTES``."""
    allow_external_uris: bool = False
    """Follow glTF buffer/image URIs that leave the asset's folder (``../``, absolute paths, ``file:``
    URIs, symbolic links pointing out). Off: only ``data:`` URIs and relative paths inside the folder
    are read. Other schemes (``http:`` ...) are never fetched. Env ``RIGPAPR_ALLOW_EXTERNAL_URIS=1``."""

    @classmethod
    def from_env(cls, environ=None) -> "ReadLimits":
        env = os.environ if environ is None else environ
        kw = {}
        for name, var in (
            ("max_file_bytes", "RIGPAPR_MAX_FILE_BYTES"),
            ("max_image_pixels", "RIGPAPR_MAX_IMAGE_PIXELS"),
            ("max_unbacked_bytes", "RIGPAPR_MAX_UNBACKED_BYTES"),
        ):
            if env.get(var):
                try:
                    kw[name] = int(env[var])
                except ValueError:
                    raise FormatError(var, f"expected an integer, got {env[var]!r}") from None
        if env.get("RIGPAPR_ALLOW_EXTERNAL_URIS"):
            kw["allow_external_uris"] = env["RIGPAPR_ALLOW_EXTERNAL_URIS"].strip().lower() in (
                "1",
                "true",
                "yes",
            )
        return cls(**kw)


def current_limits() -> ReadLimits:
    """The limits in force: the defaults overridden by the environment."""
    return ReadLimits.from_env()


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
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
        raise FormatError(
            path,
            f"the {what} is {st.st_size} bytes, more than the limit of {limits.max_file_bytes} "
            "(ReadLimits.max_file_bytes, env RIGPAPR_MAX_FILE_BYTES)",
        )
    return st.st_size


def resolve_uri(
    doc_path, uri: str, field: str, what: str = "buffer", limits: ReadLimits | None = None
) -> Path:
    """The file a (non-``data:``) URI of the document ``doc_path`` refers to, checked to be a regular file
    of bounded size inside the document's folder (unless ``limits.allow_external_uris``). FormatError
    naming the document, the field and the URI otherwise."""
    import re
    import urllib.parse

    doc_path = Path(doc_path)
    limits = current_limits() if limits is None else limits
    where = f"{what} URI {uri!r}"

    def refuse(why: str):
        raise FormatError(doc_path, f"{where}: {why}", field=field)

    if not isinstance(uri, str) or not uri:
        refuse("expected a non-empty string")
    parts = urllib.parse.urlsplit(uri)
    if parts.scheme.lower() == "file" and limits.allow_external_uris:
        rel = urllib.parse.unquote(parts.path)
    elif parts.scheme or parts.netloc:
        refuse(
            f"the scheme '{parts.scheme or '//'}' is not read; only data: URIs and relative paths inside the "
            "asset's folder are (ReadLimits.allow_external_uris, env RIGPAPR_ALLOW_EXTERNAL_URIS=1, allows "
            "file paths outside it)"
        )
    else:
        rel = urllib.parse.unquote(uri)
    if "\x00" in rel:
        refuse("contains a NUL character")
    outside = (
        rel.startswith(("/", "\\")) or Path(rel).is_absolute() or ".." in re.split(r"[\\/]", rel)
    )
    base = doc_path.resolve().parent
    try:
        target = (base / rel).resolve()
    except (OSError, RuntimeError, ValueError) as exc:
        refuse(f"cannot be resolved ({exc})")
    if not limits.allow_external_uris:
        if outside:
            refuse(
                "leads outside the asset's folder (absolute or '..'); set ReadLimits.allow_external_uris "
                "(env RIGPAPR_ALLOW_EXTERNAL_URIS=1) to follow it"
            )
        if target != base and base not in target.parents:
            refuse(
                "leads outside the asset's folder through a symbolic link; set ReadLimits.allow_external_uris "
                "(env RIGPAPR_ALLOW_EXTERNAL_URIS=1) to follow it"
            )
    try:
        check_regular_file(target, f"{what} file", limits)
    except FormatError as exc:
        refuse(str(exc))
    return target
