"""Checkpoint files that never run code on load.

A checkpoint holds only tensors and plain values (dict, list, tuple, str, bytes, int, float, bool,
None); numpy arrays and numpy scalars are stored as ``{"__ndarray__": bytes, "dtype", "shape"}``
(``"__npscalar__"`` for scalars) and restored exactly, same dtype and bits. Files are read with
``torch.load(weights_only=True)``, whose unpickler refuses any other Python object, so a planted
``checkpoint.pt`` that would execute code on unpickling is refused with an ``InputError`` instead.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from rigpapr_io.atomic import atomic_write_bytes
from rigpapr_io.errors import InputError

_ARRAY = "__ndarray__"
_SCALAR = "__npscalar__"


def encode(obj, where: str = "state"):
    """``obj`` with numpy arrays/scalars replaced by plain tagged dicts; TypeError on anything that is
    not a tensor or a plain value (so a checkpoint never needs pickle to be read back)."""
    if isinstance(obj, torch.Tensor):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError(f"{where}: object arrays cannot be checkpointed")
        a = np.ascontiguousarray(obj)
        return {_ARRAY: a.tobytes(), "dtype": a.dtype.str, "shape": list(a.shape)}
    if isinstance(obj, np.generic):
        return {_SCALAR: obj.tobytes(), "dtype": obj.dtype.str}
    if obj is None or isinstance(obj, (bool, int, float, str, bytes)):
        return obj
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, (str, int)) or isinstance(k, bool):
                raise TypeError(f"{where}: key {k!r} is not a str or int")
            out[k] = encode(v, f"{where}.{k}")
        return out
    if isinstance(obj, (list, tuple)):
        items = [encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return items if isinstance(obj, list) else tuple(items)
    raise TypeError(f"{where}: {type(obj).__name__} is not a tensor or a plain value")


def decode(obj):
    """Inverse of :func:`encode`."""
    if isinstance(obj, dict):
        if _ARRAY in obj and set(obj) == {_ARRAY, "dtype", "shape"}:
            return (
                np.frombuffer(obj[_ARRAY], dtype=np.dtype(obj["dtype"]))
                .reshape(obj["shape"])
                .copy()
            )
        if _SCALAR in obj and set(obj) == {_SCALAR, "dtype"}:
            return np.frombuffer(obj[_SCALAR], dtype=np.dtype(obj["dtype"]))[0]
        return {k: decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(decode(v) for v in obj)
    return obj


def save_state(path, state: dict) -> Path:
    """Write ``state`` to ``path`` atomically (temporary file + rename), as tensors and plain values."""
    buf = io.BytesIO()
    torch.save(encode(state), buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def load_state(path, what: str = "checkpoint") -> dict:
    """Read a file written by :func:`save_state`. InputError (naming the file) when it is missing, not a
    regular file, unreadable, or holds anything but tensors and plain values -- which is also what a
    checkpoint written by an older version (numpy objects pickled) or a planted pickle looks like."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} does not exist or is not a regular file")
    try:
        with open(path, "rb") as fh:
            st = torch.load(fh, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 -- any failure to read is the same refusal for the user
        text = str(exc)
        if "Unsupported global" in text or "Unsupported class" in text:
            raise InputError(
                f"{path}: refused to load the {what}: it holds Python objects other than tensors and plain "
                "values, which could run code when unpickled. A checkpoint written by an older version of "
                "rigpapr looks like this too: delete it (or choose a new output) and start again"
            ) from None
        detail = next(
            (ln.strip() for ln in text.splitlines() if ln.strip().startswith("Unsupported")),
            text.splitlines()[0] if text else "",
        )
        raise InputError(
            f"{path}: not a readable {what} ({type(exc).__name__}: {detail})"
        ) from None
    if not isinstance(st, dict):
        raise InputError(f"{path}: not a {what} (expected a dict, found {type(st).__name__})")
    return decode(st)
