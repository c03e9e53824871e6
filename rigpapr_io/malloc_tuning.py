"""glibc's allocator, told to keep freed memory for reuse, once per process (through
``rigpapr_io.process.tune_process``, never on import or when a renderer is built).

A render step allocates and frees tens of tensors of 1-10 MB. glibc serves blocks above its mmap
threshold with fresh ``mmap`` pages and returns the heap's top to the OS past its trim threshold, so
every step pays page faults of zeroed memory. Raising both thresholds keeps those blocks in the heap;
the cost is that memory freed by the process stays mapped in it (RSS does not fall back after a
peak), which a long-running fit or render wants anyway.

A user who sets ``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` or ``MALLOC_TOP_PAD_`` (glibc's
own variables) or ``RIGPAPR_MALLOC=default`` keeps glibc's behaviour. Not glibc (macOS, Windows,
musl): nothing is done.
"""

from __future__ import annotations

import ctypes
import os
import platform

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 256 * 1024 * 1024
TRIM_THRESHOLD = 1024 * 1024 * 1024

_state: dict = {}


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds (see the module docstring); True when they are in effect.
    Idempotent and cheap: the first call decides for the process."""
    if "applied" in _state:
        return _state["applied"]
    applied = False
    user_set = any(
        k in os.environ
        for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")
    )
    if (
        not user_set
        and os.environ.get("RIGPAPR_MALLOC", "") != "default"
        and platform.system() == "Linux"
        and platform.libc_ver()[0] == "glibc"
    ):
        try:
            libc = ctypes.CDLL("libc.so.6")
            applied = bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
                libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
            )
        except (OSError, AttributeError):
            applied = False
    _state["applied"] = applied
    return applied
