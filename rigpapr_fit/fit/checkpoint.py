"""Atomic checkpoints and interruption handling: a fit interrupted (Ctrl-C, SIGTERM, killed)
resumes from its last checkpoint and, because every random stream is keyed by (phase, frame,
iteration) and the optimiser state is saved with the parameters, ends where an uninterrupted
fit would."""

from __future__ import annotations

import contextlib
import hashlib
import signal
import threading
from pathlib import Path

import numpy as np
import torch

from rigpapr_io.errors import InputError

from ..state_io import load_state, save_state

# 2: tensors and plain values only, read with torch.load(weights_only=True) (rigpapr_fit.state_io)
CHECKPOINT_VERSION = 2


def fingerprint(*arrays, extra: str = "") -> str:
    """sha256 of the given arrays' bytes (and shapes) plus ``extra``: what a checkpoint belongs to."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    h.update(extra.encode())
    return h.hexdigest()


class Checkpointer:
    """One checkpoint file ``path`` holding a dict; written atomically (temporary file + rename)."""

    def __init__(self, path, fingerprint: str):
        self.path = Path(path)
        self.fingerprint = fingerprint
        self.state: dict = {"version": CHECKPOINT_VERSION, "fingerprint": fingerprint}
        self.saves = 0

    def load(self) -> bool:
        """Load an existing checkpoint (True) or start empty (False). A checkpoint of another fit
        (other inputs or settings) raises InputError rather than mixing the two; so does a file holding
        anything but tensors and plain values (it is never unpickled, see ``rigpapr_fit.state_io``)."""
        if not self.path.exists() and not self.path.is_symlink():
            return False
        try:
            st = load_state(self.path, "fit checkpoint")
        except InputError as exc:
            raise InputError(f"--resume: {exc}") from None
        if st.get("version") != CHECKPOINT_VERSION:
            raise InputError(
                f"--resume: {self.path} is a fit checkpoint of version {st.get('version')!r}, this "
                f"version of rigpapr reads version {CHECKPOINT_VERSION}: delete it (or use a new --out)"
            )
        if st.get("fingerprint") != self.fingerprint:
            raise InputError(
                f"--resume: checkpoint {self.path} belongs to a fit with other inputs or settings; "
                "use the same cloud, rig, video, priors and settings (or a new --out)"
            )
        self.state = st
        return True

    def save(self) -> None:
        save_state(self.path, self.state)
        self.saves += 1


class Interrupt:
    """While active, SIGINT/SIGTERM set a flag instead of raising mid-step; the loops check it at
    iteration boundaries, write a checkpoint, then raise KeyboardInterrupt. A second signal raises
    at once. Only installs handlers in the main thread."""

    def __init__(self):
        self.requested = False
        self._old = {}

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    @contextlib.contextmanager
    def active(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handler)
        try:
            yield self
        finally:
            for s, h in self._old.items():
                signal.signal(s, h)
            self._old.clear()

    def check(self, ckpt: Checkpointer | None, prepare=None) -> None:
        """At an iteration boundary: when a stop was requested, ``prepare()`` (record the current state),
        save the checkpoint and raise KeyboardInterrupt."""
        if self.requested:
            if ckpt is not None:
                if prepare is not None:
                    prepare()
                ckpt.save()
            raise KeyboardInterrupt


def to_cpu(obj):
    """Detached CPU copies of every tensor in a nested structure (for torch.save)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu().clone()
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_cpu(v) for v in obj)
    return obj
