"""A subject's record of finished stages: ``<out>/<subject>/state.json``, written atomically.

Only the task running one of the subject's stages writes it (a subject runs one stage at a time),
and only after that stage's outputs are in place, so a record means the outputs exist. Each record
carries the stage's ``key``: a digest of everything the stage's result depends on (its options, its
input files' sizes and modification times, the keys of the stages before it). A stage is done when its
record exists with the key it would have now and its outputs are still there."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rigpapr_io.atomic import atomic_write_text

__all__ = ["StageRecord", "SubjectState", "read_state", "write_record", "input_signature", "digest"]

STATE_FILE = "state.json"
STATE_SCHEMA = "rigpapr.batch_state/1"


@dataclass(frozen=True)
class StageRecord:
    """A finished stage: its key, wall ``seconds``, peak resident memory of its task (``peak_rss`` bytes),
    ``outputs`` (paths relative to the subject folder), the ``attempt`` that finished it and its ``pid``."""

    key: str
    seconds: float
    peak_rss: int
    outputs: tuple
    attempt: int = 1
    pid: int = 0


@dataclass
class SubjectState:
    """The parsed state file: finished stages by name."""

    stages: dict = field(default_factory=dict)

    def done(self, stage: str, key: str, folder: Path) -> bool:
        r = self.stages.get(stage)
        return r is not None and r.key == key and all((folder / p).exists() for p in r.outputs)


def read_state(folder) -> SubjectState:
    """The state in ``folder`` (empty when there is none or it cannot be parsed: then every stage is redone)."""
    p = Path(folder) / STATE_FILE
    try:
        d = json.loads(p.read_text())
        if d.get("schema") != STATE_SCHEMA:
            return SubjectState()
        return SubjectState(
            {
                k: StageRecord(**{**v, "outputs": tuple(v["outputs"])})
                for k, v in d["stages"].items()
            }
        )
    except (OSError, ValueError, KeyError, TypeError):
        return SubjectState()


def write_record(folder, stage: str, record: StageRecord) -> None:
    """Add (or replace) ``stage``'s record and drop the records of the stages after it (they used the old output)."""
    from .manifest import STAGES

    folder = Path(folder)
    st = read_state(folder)
    later = STAGES[STAGES.index(stage) + 1 :]
    stages = {k: v for k, v in st.stages.items() if k not in later}
    stages[stage] = record
    atomic_write_text(
        folder / STATE_FILE,
        json.dumps(
            {"schema": STATE_SCHEMA, "stages": {k: asdict(v) for k, v in stages.items()}}, indent=2
        ),
    )


def input_signature(path) -> list:
    """(relative name, size, mtime_ns) of a file, or of every file under a folder: a cheap change detector."""
    p = Path(path)
    if p.is_file():
        s = p.stat()
        return [[p.name, s.st_size, s.st_mtime_ns]]
    out = []
    for root, dirs, files in os.walk(p):
        dirs.sort()
        for f in sorted(files):
            q = Path(root) / f
            s = q.stat()
            out.append([str(q.relative_to(p)), s.st_size, s.st_mtime_ns])
    return out


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:32]
