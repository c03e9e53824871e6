"""``run_batch``: every subject's pending stages through an engine, with retries, progress, a JSON-lines log and
the summary.

Each subject runs its stages one after the other (a stage's task is submitted when the one before it has
finished); different subjects run side by side, as many at a time as the engine has room for. A stage already
recorded as done with the same key is skipped (:mod:`.state`); a subject whose stage fails stops there with its
error, the others go on; a task whose worker dies is re-run up to ``retries`` times (the fit and the pretraining
resume from their checkpoints). Ctrl-C (or SIGTERM) asks the running tasks to stop at a safe point, writes the
summary and raises KeyboardInterrupt; running the batch again continues where it stopped.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from rigpapr_io.errors import InputError

from .engines import make_engine
from .manifest import Manifest, load_manifest
from .report import SubjectRow, subject_row, write_summary
from .stages import RUNNING_FILE, StageOutcome, StageTask, stage_keys
from .state import read_state

__all__ = ["BatchResult", "run_batch", "LOG_FILE"]

LOG_FILE = "batch.jsonl"


@dataclass
class BatchResult:
    """The outcome of :func:`run_batch`: one SubjectRow per subject (manifest order), the output folder ``out``,
    the summary files ``paths`` (md, csv, json, log), the ``engine`` name, ``wall_seconds`` of this run,
    ``tasks_run`` (stage tasks executed, retries included) and ``interrupted``."""

    rows: list
    out: Path
    paths: dict
    engine: str
    wall_seconds: float
    tasks_run: int = 0
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        """True when every subject finished all its stages."""
        return not self.interrupted and all(r.status == "done" for r in self.rows)

    def row(self, name: str) -> SubjectRow:
        return next(r for r in self.rows if r.subject == name)


class _Log:
    """Appends one JSON object per line (``t``: UTC time, ``event``, fields) to the batch log."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "a", encoding="utf-8")

    def __call__(self, event: str, **kw) -> None:
        t = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")
        self._f.write(json.dumps({"t": t, "event": event, **kw}, default=str) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class _Progress:
    """Subjects done / failed / running / waiting and an ETA: one rewritten line on a terminal, else a line per
    change."""

    def __init__(self, stream, total: int, enabled: bool):
        self.stream, self.total, self.enabled = stream, total, enabled
        self.tty = enabled and hasattr(stream, "isatty") and stream.isatty()
        self.t0 = time.perf_counter()
        self._last = None

    def show(
        self, done: int, failed: int, running: int, finished_here: int, final: bool = False
    ) -> None:
        if not self.enabled:
            return
        waiting = self.total - done - failed - running
        el = time.perf_counter() - self.t0
        left = self.total - done - failed
        eta = "—" if finished_here == 0 or left == 0 else _hms(el / finished_here * left)
        line = (
            f"rigpapr batch: {done}/{self.total} done, {failed} failed, {running} running, {waiting} waiting; "
            f"elapsed {_hms(el)}, ETA {eta}"
        )
        key = (done, failed, running)
        if self.tty:
            self.stream.write("\r" + line.ljust(100) + ("\n" if final else ""))
            self.stream.flush()
        elif key != self._last or final:
            self.stream.write(line + "\n")
            self.stream.flush()
        self._last = key


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


@contextlib.contextmanager
def _exclusive(out: Path):
    """Hold ``OUT/.batch.lock`` (an advisory lock) for the run: a second batch on the same folder is refused."""
    import fcntl
    import os

    f = open(out / ".batch.lock", "a+", encoding="utf-8")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise InputError(
            f"{out}: another rigpapr batch is running on this output folder ({holder})"
        ) from None
    f.truncate(0)
    f.write(f"pid {os.getpid()}")
    f.flush()
    try:
        yield
    finally:
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()


@contextlib.contextmanager
def _sigterm_as_interrupt():
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_batch(
    manifest,
    out=None,
    *,
    engine: str = "local",
    workers: int | None = None,
    threads: int | None = None,
    retries: int | None = None,
    ray_address: str | None = None,
    device: str | None = None,
    progress: bool = True,
    stream=None,
) -> BatchResult:
    """Run a batch.

    manifest: a :class:`Manifest` or the path of a TOML manifest (checked in full before any work); out: the output
    folder (default: the manifest's ``[batch] out``); engine: "local" or "ray"; workers: local worker processes
    (default: the cores divided by ``threads``; on Ray, the CPUs of a local cluster it starts); threads: torch
    threads per worker (default: the manifest's, else 1); retries: re-runs of a task whose worker died (default:
    the manifest's, else 2); ray_address: "auto", "ray://host:port" or None (``ray.init()``); device: torch device
    of every stage (default: a stage that asks for a GPU in the manifest's resources runs on "cuda", the others on
    their own default); progress: print progress to ``stream`` (default stderr).
    After Ctrl-C / SIGTERM the running tasks stop at a safe point and the result says ``interrupted``."""
    t0 = time.perf_counter()
    m = manifest if isinstance(manifest, Manifest) else load_manifest(manifest)
    out = Path(out).resolve() if out is not None else (Path(m.out) if m.out else None)
    if out is None:
        raise InputError(f"{m.path}: batch: out: no output folder; give --out or [batch] out")
    threads = threads or m.threads
    retries = m.retries if retries is None else retries
    if retries < 0:
        raise InputError(f"--retries: expected >= 0, got {retries}")
    out.mkdir(parents=True, exist_ok=True)
    with _exclusive(out):
        return _run(
            m,
            out,
            engine,
            workers,
            threads,
            retries,
            ray_address,
            device,
            progress,
            sys.stderr if stream is None else stream,
            t0,
        )


def _run(
    m, out, engine, workers, threads, retries, ray_address, device, progress, stream, t0
) -> BatchResult:
    log = _Log(out / LOG_FILE)
    subjects = {s.name: s for s in m.subjects}
    keys, pending, skipped = {}, {}, {}
    for s in m.subjects:  # what is left of each subject
        keys[s.name] = stage_keys(s)
        st = read_state(out / s.name)
        first = next(
            (
                i
                for i, stg in enumerate(s.stages)
                if not st.done(stg, keys[s.name][stg], out / s.name)
            ),
            len(s.stages),
        )
        skipped[s.name], pending[s.name] = list(s.stages[:first]), list(s.stages[first:])
    log(
        "batch_start",
        manifest=m.path,
        out=str(out),
        engine=engine,
        subjects=len(subjects),
        pending={k: v for k, v in pending.items() if v},
    )
    for name, stg in skipped.items():
        if stg:
            log("skip", subject=name, stages=stg)
    status = {n: ("done" if not pending[n] else "pending") for n in subjects}
    errors, attempts, ran = {}, {n: 0 for n in subjects}, {n: [] for n in subjects}
    prog = _Progress(stream, len(subjects), progress)
    inflight: dict = {}
    interrupted, tasks_run, finished_here = False, 0, 0
    eng = None
    counts = lambda: (
        sum(v == "done" for v in status.values()),
        sum(v == "failed" for v in status.values()),  # noqa: E731
        len(inflight),
    )

    def task_for(name: str, attempt: int) -> StageTask:
        stage = pending[name][0]
        res = m.resources_for(stage)
        dev = device or ("cuda" if res.num_gpus > 0 else None)
        return StageTask(subjects[name], stage, keys[name][stage], str(out), attempt, threads, dev)

    def submit(name: str, attempt: int) -> None:
        nonlocal tasks_run
        task = task_for(name, attempt)
        inflight[eng.submit(task)] = task
        status[name] = "running"
        tasks_run += 1
        log("stage_start", subject=name, stage=task.stage, attempt=attempt)

    try:
        with _sigterm_as_interrupt():
            todo = [n for n in subjects if pending[n]]
            if todo:
                eng = make_engine(
                    engine,
                    workers=workers,
                    threads=threads,
                    retries=retries,
                    ray_address=ray_address,
                    resources=m.resources_for,
                )
            prog.show(*counts(), finished_here)
            while todo or inflight:
                while todo and len(inflight) < eng.capacity:
                    submit(todo.pop(0), 1)
                for handle, res in eng.wait(inflight, timeout=1.0):
                    task = inflight.pop(handle)
                    name = task.subject.name
                    if isinstance(res, StageOutcome) and res.ok:
                        log(
                            "stage_done",
                            subject=name,
                            stage=task.stage,
                            seconds=round(res.seconds, 3),
                            peak_rss=res.peak_rss,
                            pid=res.pid,
                            attempt=task.attempt,
                            **({"resources": res.resources} if res.resources else {}),
                        )
                        ran[name].append(task.stage)
                        pending[name].pop(0)
                        if pending[name]:
                            submit(name, 1)
                        else:
                            status[name] = "done"
                            finished_here += 1
                            log("subject_done", subject=name)
                    elif isinstance(res, StageOutcome):
                        status[name], errors[name] = "failed", f"{task.stage}: {res.error}"
                        finished_here += 1
                        log(
                            "stage_failed",
                            subject=name,
                            stage=task.stage,
                            error=res.error,
                            pid=res.pid,
                        )
                        log("subject_failed", subject=name, stage=task.stage, error=res.error)
                    else:  # WorkerDied
                        attempts[name] += 1
                        local_retry = eng.name == "local" and task.attempt <= retries
                        log(
                            "worker_died",
                            subject=name,
                            stage=task.stage,
                            attempt=task.attempt,
                            detail=res.detail,
                            retry=local_retry,
                        )
                        if local_retry:
                            submit(name, task.attempt + 1)
                        else:
                            status[name] = "failed"
                            errors[name] = f"{task.stage}: {res.detail}" + (
                                f" ({task.attempt} attempts)" if eng.name == "local" else ""
                            )
                            finished_here += 1
                            log(
                                "subject_failed", subject=name, stage=task.stage, error=errors[name]
                            )
                prog.show(*counts(), finished_here)
    except KeyboardInterrupt:
        interrupted = True
        log("interrupted", running=[t.subject.name for t in inflight.values()])
        if eng is not None:
            pids = []
            for t in inflight.values():
                with contextlib.suppress(OSError, ValueError):
                    pids.append(
                        json.loads((out / t.subject.name / RUNNING_FILE).read_text())["pid"]
                    )
            with contextlib.suppress(KeyboardInterrupt):
                eng.stop(list(inflight), pids)
        for t in inflight.values():
            status[t.subject.name] = "interrupted"
        for n, v in status.items():
            if v == "pending":
                status[n] = "interrupted"
    finally:
        if eng is not None:
            with contextlib.suppress(Exception, KeyboardInterrupt):
                eng.close()
    rows = [
        subject_row(n, out / n, status[n], s.stages, ran[n], skipped[n], attempts[n], errors.get(n))
        for n, s in subjects.items()
    ]
    wall = time.perf_counter() - t0
    paths = write_summary(
        out,
        rows,
        {
            "manifest": m.path,
            "engine": engine,
            "wall_seconds": wall,
            "tasks_run": tasks_run,
            "interrupted": interrupted,
        },
    )
    paths["log"] = out / LOG_FILE
    log(
        "batch_end",
        wall_seconds=round(wall, 3),
        tasks_run=tasks_run,
        interrupted=interrupted,
        done=sum(r.status == "done" for r in rows),
        failed=sum(r.status == "failed" for r in rows),
    )
    log.close()
    prog.show(*counts()[:2], 0, finished_here, final=True)
    return BatchResult(rows, out, paths, engine, wall, tasks_run, interrupted)
