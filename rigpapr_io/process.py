"""Process-wide tuning for long renders and fits: an explicit call, never a side effect.

``tune_process()`` changes two things that belong to the whole process, not to one object:

- glibc's allocator keeps freed memory for reuse (``malloc_tuning.keep_freed_memory``): a render
  step's many short-lived multi-MB tensors are then served from the heap instead of fresh, zeroed
  ``mmap`` pages, so the step does not spend its time in page faults; memory the process frees stays
  mapped in it;
- numba's threading layer becomes ``workqueue`` (``numba_threads.prefer_workqueue``), whose workers
  sleep between parallel calls (the default OpenMP layer's spinning workers slow the torch ops that
  follow each compiled selection).

The ``rigpapr`` command line calls it once, before it imports a verb. A program that uses the library
for renders or fits calls it once at start, before importing the heavy libraries and before the first
compiled kernel runs (raised thresholds may not take hold of a heap that other libraries have already
laid out). Importing a
module or building a renderer never calls it. A user's ``MALLOC_*`` / ``RIGPAPR_MALLOC=default`` and
``NUMBA_THREADING_LAYER`` settings win over it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ProcessTuning", "tune_process"]


@dataclass(frozen=True)
class ProcessTuning:
    """What ``tune_process`` left in effect."""

    allocator_keeps_freed_memory: bool
    """True when glibc's mmap and trim thresholds were raised (False off glibc or when the user chose)."""
    numba_threading_layer: str
    """numba's threading layer in effect ("none" without numba; "default" when numba's threads had
    already started before the call; "untouched" when not asked to choose)."""


def tune_process(*, allocator: bool = True, numba_threads: bool = True) -> ProcessTuning:
    """Apply the process-wide tuning described in the module docstring; idempotent. ``allocator=False``
    leaves glibc alone (a program that measures memory as an untuned process has it), ``numba_threads
    =False`` leaves numba's threading layer alone."""
    from .malloc_tuning import _state, keep_freed_memory
    from .numba_threads import prefer_workqueue

    kept = keep_freed_memory() if allocator else bool(_state.get("applied", False))
    return ProcessTuning(kept, prefer_workqueue() if numba_threads else "untouched")
