"""numba's threading layer, chosen once for every compiled kernel of the project (through
``rigpapr_io.process.tune_process``, never on import)."""

from __future__ import annotations

import importlib.util
import os
import sys


def prefer_workqueue() -> str:
    """Choose numba's ``workqueue`` threading layer if numba has not started its threads yet.

    The default ``omp`` layer's OpenMP workers keep spinning after each parallel call and slow the
    torch ops that follow on a small CPU; ``workqueue`` workers sleep. Before numba is imported this
    only sets ``NUMBA_THREADING_LAYER`` for the process (numba is not imported here); after, it sets
    numba's config while its thread pool is not yet up (a private numba attribute says so). A user who
    set ``NUMBA_THREADING_LAYER`` keeps their choice. Returns the layer in effect ("none" without numba)."""
    if "numba" not in sys.modules:
        if importlib.util.find_spec("numba") is None:
            return "none"
        os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
        return os.environ["NUMBA_THREADING_LAYER"]
    try:
        import numba
        import numba.np.ufunc.parallel as par
    except Exception:  # noqa: BLE001 - a broken numba: nothing to do
        return "none"
    if not par._is_initialized and numba.config.THREADING_LAYER == "default":
        numba.config.THREADING_LAYER = "workqueue"
    return numba.config.THREADING_LAYER
