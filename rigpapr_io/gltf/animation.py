"""glTF 2.0 animation evaluation: one sampler's value at any time, for the reader, the checks and the
authoring side (synth, rig scoring). Plain numpy, no file access."""

from __future__ import annotations

import numpy as np

from ..transforms import slerp

__all__ = ["sample_channel"]


def sample_channel(
    times: np.ndarray,
    vals: np.ndarray,
    interp: str,
    query: np.ndarray,
    rotation: bool,
    key_snap: float = 1e-3,
) -> np.ndarray:
    """Values [Q, C] of a glTF animation sampler at ``query`` times [Q] (seconds, float64), as glTF 2.0
    defines them: STEP holds the previous key, LINEAR lerps (slerps rotations, shorter arc), CUBICSPLINE
    is the cubic Hermite spline of the keys and their tangents (scaled by the key interval; rotations
    renormalized). Before the first key the first value, after the last the last; within ``key_snap``
    times the shortest key interval of a key (or float32 resolution of the time) the key value exactly,
    so frame times computed in float32 land on their keys (0: only at float32 resolution).

    times [K] strictly increasing; vals [K, C] (or [3K, C] for CUBICSPLINE: in-tangent, value,
    out-tangent per key); rotations wxyz."""
    k = len(times)
    if interp == "CUBICSPLINE":
        cs = vals.reshape(k, 3, -1)
        a_in, v, b_out = cs[:, 0], cs[:, 1], cs[:, 2]
    else:
        v = vals
    query = np.asarray(query, np.float64)
    if k == 1:
        return np.repeat(v[:1], len(query), axis=0)
    dt_min = np.diff(times).min()
    tol = np.maximum(key_snap * dt_min, 4 * np.finfo(np.float32).eps * np.abs(query))
    near = np.clip(np.searchsorted(times, query), 0, k - 1)
    prev = np.clip(near - 1, 0, k - 1)
    near = np.where(np.abs(times[prev] - query) < np.abs(times[near] - query), prev, near)
    hit = np.abs(times[near] - query) <= tol
    i0 = np.clip(np.searchsorted(times, query, side="right") - 1, 0, k - 2)
    u = np.clip((query - times[i0]) / (times[i0 + 1] - times[i0]), 0.0, 1.0)
    if interp == "STEP":
        out = v[np.where(query >= times[-1], k - 1, i0)]
    elif interp == "LINEAR":
        if rotation:
            out = slerp(v[i0], v[i0 + 1], u)
        else:
            out = v[i0] * (1 - u[:, None]) + v[i0 + 1] * u[:, None]
    else:
        d = (times[i0 + 1] - times[i0])[:, None]
        uu = u[:, None]
        h00, h10, h01, h11 = (
            2 * uu**3 - 3 * uu**2 + 1,
            uu**3 - 2 * uu**2 + uu,
            -2 * uu**3 + 3 * uu**2,
            uu**3 - uu**2,
        )
        out = h00 * v[i0] + h10 * d * b_out[i0] + h01 * v[i0 + 1] + h11 * d * a_in[i0 + 1]
        if rotation:
            out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    out = np.where(query[:, None] <= times[0], v[:1], out)
    out = np.where(query[:, None] >= times[-1], v[-1:], out)
    return np.where(hit[:, None], v[near], out)
