"""numba's threading layer, chosen once for every compiled kernel of the project."""
from __future__ import annotations


def prefer_workqueue() -> str:
    """Choose numba's ``workqueue`` threading layer if numba has not started its threads yet.

    With the default ``omp`` layer, numba's OpenMP workers keep spinning after each parallel
    call and slow every following torch op 3-5x on a 2-core CPU (measured in static training:
    one forward+backward of 40k ray-point pairs took 1.2 s before the first selection call and
    5-7 s after it; with ``workqueue`` or ``OMP_WAIT_POLICY=PASSIVE`` it stays 1.1 s). A user who
    set ``NUMBA_THREADING_LAYER`` keeps their choice. Returns the layer in effect."""
    try:
        import numba
        import numba.np.ufunc.parallel as par
    except Exception:  # noqa: BLE001 - numba absent: nothing to do
        return "none"
    if not par._is_initialized and numba.config.THREADING_LAYER == "default":
        numba.config.THREADING_LAYER = "workqueue"
    return numba.config.THREADING_LAYER
