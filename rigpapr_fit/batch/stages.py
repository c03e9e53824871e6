"""One stage of one subject, as a task an engine runs: ``run_stage(StageTask) -> StageOutcome``.

Each stage drives the project's own stage API (``synthesize``, ``pretrain``, ``rig_asset``, ``fit``,
``rigpapr_io.save``/``validate``, ``evaluate``, the ``render`` verb's turntable) and writes into the
subject's folder ``<out>/<name>/``:

| stage | folder | written how |
|---|---|---|
| synth | ``synth/`` | ``synthesize`` renders into a temporary folder and renames it into place |
| pretrain | ``pretrain/cloud.usdc`` | in place, atomic files; resumes from its checkpoint |
| rig | ``rig/rig.glb``, ``rig/rig.png`` | a temporary folder renamed into place |
| fit | ``fit/asset.usdc``, ``fit/asset.glb``, metrics, previews | in place, atomic files; resumes from its checkpoint |
| export | ``export/<name>.<fmt>``, ``export/validation.json`` | a temporary folder renamed into place |
| eval | ``eval/report.md``, ``metrics.csv``, ``metrics.json``, images | a temporary folder renamed into place |
| turntable | ``turntable/*.png``, ``.mp4`` | a temporary folder renamed into place |

Then the task records the stage in ``state.json`` (:mod:`.state`). A stage's printed output goes to
``logs/<stage>.log`` in the subject's folder; an error's traceback to ``logs/<stage>.error.txt``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from .manifest import STAGES, Subject, stage_settings
from .state import StageRecord, digest, input_signature, write_record

__all__ = ["StageTask", "StageOutcome", "run_stage", "stage_keys", "subject_paths", "RUNNING_FILE"]

RUNNING_FILE = "running.json"
STAGE_MARK = "batch_stage.json"
RESUMABLE = ("pretrain", "fit")


@dataclass(frozen=True)
class StageTask:
    """What a worker needs to run one stage: the subject, the stage, its ``key`` (recorded when done), the batch
    output folder ``out``, the ``attempt`` (1 on the first try), torch ``threads`` and the torch ``device``
    (None: the stage's own default, CUDA where available)."""

    subject: Subject
    stage: str
    key: str
    out: str
    attempt: int = 1
    threads: int = 1
    device: str | None = None


@dataclass(frozen=True)
class StageOutcome:
    """How a task ended: ``ok``, or ``error`` (one line; the traceback is in the subject's logs); wall
    ``seconds``; ``peak_rss`` (bytes: the worker's peak resident memory while the task ran; a reused worker starts
    from what it already holds); the worker's ``pid``; ``resources``: what Ray assigned to the task (None
    elsewhere)."""

    subject: str
    stage: str
    ok: bool
    seconds: float
    peak_rss: int
    pid: int
    attempt: int
    error: str | None = None
    resources: dict | None = None


@dataclass(frozen=True)
class SubjectPaths:
    """Where a subject's stages read their inputs from (given in the manifest or written by an earlier stage)."""

    folder: Path
    cloud: Path | None
    rig: Path | None
    video: Path | None
    camera: Path | None
    masks: Path | None
    depth: Path | None
    tracks: Path | None
    gt: Path | None
    static: Path | None


def subject_paths(subject: Subject, out) -> SubjectPaths:
    f = Path(out) / subject.name
    p = lambda v: Path(v) if v else None  # noqa: E731
    synth = f / "synth"
    from_synth = subject.source is not None
    return SubjectPaths(
        folder=f,
        cloud=f / "pretrain" / "cloud.usdc" if "pretrain" in subject.stages else p(subject.cloud),
        rig=f / "rig" / "rig.glb" if "rig" in subject.stages else p(subject.rig),
        video=synth / "video" / "frames" if from_synth else p(subject.video),
        camera=synth / "video" / "camera.json" if from_synth else p(subject.camera),
        masks=synth / "video" / "masks" if from_synth else p(subject.masks),
        depth=synth / "video" / "depth" if from_synth else p(subject.depth),
        tracks=p(subject.tracks),
        gt=synth if from_synth else p(subject.gt),
        static=synth / "static" if from_synth else p(subject.static),
    )


# ------------------------------------------------------------------------------------------------ keys
_STAGE_INPUTS = {
    "synth": ("source",),
    "pretrain": ("static",),
    "rig": ("cloud",),
    "fit": ("cloud", "rig", "video", "camera", "masks", "depth", "tracks"),
    "export": (),
    "eval": ("gt",),
    "turntable": (),
}


def _settings_dict(settings) -> dict | None:
    if settings is None:
        return None
    d = (
        settings.to_dict()
        if hasattr(settings, "to_dict")
        else __import__("dataclasses").asdict(settings)
    )
    for k in (
        "device",
        "num_threads",
        "torch_threads",
        "progress",
        "write_preview",
        "render_batch",
        "render_batch_rays",
        "checkpoint_every",
    ):
        d.pop(k, None)
    return d


def stage_keys(subject: Subject) -> dict:
    """Each of the subject's stages' key: its settings, its given inputs' signatures and the previous stage's key.
    Threads, device and progress are left out (they do not change what a stage is asked to make)."""
    keys, prev = {}, None
    for stage in subject.stages:
        inputs = {
            k: input_signature(getattr(subject, k))
            for k in _STAGE_INPUTS[stage]
            if getattr(subject, k)
        }
        keys[stage] = digest(
            {
                "stage": stage,
                "settings": _settings_dict(stage_settings(subject, stage)),
                "options": subject.options.get(stage, {}),
                "inputs": inputs,
                "previous": prev,
            }
        )
        prev = keys[stage]
    return keys


# ------------------------------------------------------------------------------------------------ memory
def _reset_peak_rss() -> None:
    """Linux: reset this process's peak RSS (VmHWM), so a reused worker reports each task's own peak."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def _peak_rss() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


# ------------------------------------------------------------------------------------------------ helpers
@contextlib.contextmanager
def _atomic_dir(target: Path):
    """A temporary sibling folder renamed onto ``target`` when the block succeeds (removed when it fails)."""
    tmp = target.parent / f".{target.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if target.exists():  # an unrecorded earlier output (its record is missing or stale)
        shutil.rmtree(target)
    os.replace(tmp, target)


def _resumable_dir(target: Path, key: str) -> bool:
    """Prepare a stage folder that the stage writes in place: True (resume) when it belongs to the same key,
    else it is emptied for a fresh start."""
    import json

    from rigpapr_io.atomic import atomic_write_text

    mark = target / STAGE_MARK
    try:
        if json.loads(mark.read_text()).get("key") == key:
            return True
    except (OSError, ValueError, AttributeError):
        pass
    shutil.rmtree(target, ignore_errors=True)
    target.mkdir(parents=True)
    atomic_write_text(mark, json.dumps({"key": key}))
    return False


def _clean_leftovers(folder: Path) -> None:
    for p in folder.glob(".*.tmp-*"):
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


def _renderer_background(asset):
    r = asset.renderer
    return (
        tuple((r.settings or {}).get("bkg_colour", (1.0, 1.0, 1.0)))
        if r is not None
        else (1.0, 1.0, 1.0)
    )


# ------------------------------------------------------------------------------------------------ stages
def _synth(task: StageTask, sp: SubjectPaths) -> list:
    from rigpapr_fit.synth import synthesize

    synthesize(stage_settings(task.subject, "synth"), sp.folder / "synth")
    return ["synth/manifest.json"]


def _pretrain(task: StageTask, sp: SubjectPaths) -> list:
    from rigpapr_fit.pretrain import pretrain

    s = stage_settings(task.subject, "pretrain")
    s.torch_threads = task.threads
    resume = _resumable_dir(sp.folder / "pretrain", task.key)
    if resume:
        print("resuming the pretraining from its checkpoint (if it wrote one)", flush=True)
    pretrain(sp.static, sp.cloud, s, resume=resume, device=task.device, progress=False)
    return ["pretrain/cloud.usdc"]


def _rig(task: StageTask, sp: SubjectPaths) -> list:
    import rigpapr_io
    from rigpapr_fit.rig import rig_asset
    from rigpapr_fit.rig.draw import save_rig_image

    cloud = rigpapr_io.load(sp.cloud)
    with _atomic_dir(sp.folder / "rig") as tmp:
        rig = rig_asset(cloud, stage_settings(task.subject, "rig"))
        rig.provenance.add_source(sp.cloud, "cloud")
        rigpapr_io.save(rig, tmp / "rig.glb")
        sk = rig.skeleton
        save_rig_image(
            tmp / "rig.png",
            rig.points.positions,
            sk.bind_matrices[:, :3, 3],
            sk.parents,
            rig.skin.dense(sk.num_joints),
        )
    return ["rig/rig.glb", "rig/rig.png"]


def _fit(task: StageTask, sp: SubjectPaths) -> list:
    import rigpapr_io
    from rigpapr_fit.fit import fit, load_video_inputs

    s = stage_settings(task.subject, "fit")
    if s.num_threads is None:
        s.num_threads = task.threads
    if task.device is not None:
        s.device = task.device
    cloud = rigpapr_io.load(sp.cloud)
    rig = rigpapr_io.load(sp.rig) if sp.rig is not None else None
    video = load_video_inputs(
        sp.video,
        sp.camera,
        masks=sp.masks,
        depth=sp.depth,
        tracks=sp.tracks,
        max_frames=s.max_frames,
        background=_renderer_background(cloud),
    )
    out = sp.folder / "fit"
    resume = _resumable_dir(out, task.key)
    if resume and (out / "checkpoint.pt").exists():
        print(f"resuming the fit from {out / 'checkpoint.pt'}", flush=True)
    srcs = [("cloud", str(sp.cloud))] + ([("rig", str(sp.rig))] if sp.rig is not None else [])
    fit(cloud, rig, video, s, out, resume=resume, progress=False, sources=srcs)
    return ["fit/asset.usdc", "fit/asset.glb", "fit/metrics.json"]


def _export(task: StageTask, sp: SubjectPaths) -> list:
    import json

    import rigpapr_io
    from rigpapr_io.atomic import atomic_write_text
    from rigpapr_io.errors import InputError

    subj = task.subject
    formats = subj.option("export", "formats", ["usdc", "glb"])
    check = subj.option("export", "validate", True)
    asset = rigpapr_io.load(sp.folder / "fit" / "asset.usdc")
    with _atomic_dir(sp.folder / "export") as tmp:
        reports = {}
        for fmt in formats:
            path = tmp / f"{subj.name}.{fmt}"
            rigpapr_io.save(asset, path)
            if check:
                rep = rigpapr_io.validate(path)
                reports[path.name] = rep.to_dict() | {"path": f"export/{path.name}"}
                if not rep.ok:
                    first = next(p for p in rep.problems if p.severity == "error")
                    raise InputError(
                        f"export: {path.name} failed validation: {first.where}: {first.message}"
                    )
        atomic_write_text(tmp / "validation.json", json.dumps(reports, indent=2, default=str))
    return [f"export/{subj.name}.{fmt}" for fmt in formats] + ["export/validation.json"]


def _eval(task: StageTask, sp: SubjectPaths) -> list:
    import torch

    import rigpapr_io
    from rigpapr_fit.evaluate import evaluate

    subj = task.subject
    asset = rigpapr_io.load(sp.folder / "fit" / "asset.usdc")
    with _atomic_dir(sp.folder / "eval") as tmp:
        evaluate(
            asset,
            sp.gt,
            out_dir=tmp,
            max_novel=subj.option("eval", "max_novel"),
            lpips=subj.option("eval", "lpips", True),
            max_frames=asset.clip(0).num_frames,
            device=torch.device(task.device) if task.device else None,
        )
    return ["eval/metrics.json", "eval/report.md"]


def _turntable(task: StageTask, sp: SubjectPaths) -> list:
    import argparse

    from rigpapr_io.commands import render

    subj = task.subject
    with _atomic_dir(sp.folder / "turntable") as tmp:
        parser = argparse.ArgumentParser()
        render.add_arguments(parser)
        argv = [
            str(sp.folder / "fit" / "asset.glb"),
            "--out",
            str(tmp),
            "--turntable",
            str(subj.option("turntable", "views", 8)),
            "--device",
            task.device or "cpu",
        ]
        if subj.option("turntable", "size") is not None:
            argv += ["--size", str(subj.option("turntable", "size"))]
        render.run(parser.parse_args(argv))
    return ["turntable/contact_sheet.png"]


RUNNERS = {
    "synth": _synth,
    "pretrain": _pretrain,
    "rig": _rig,
    "fit": _fit,
    "export": _export,
    "eval": _eval,
    "turntable": _turntable,
}
assert tuple(RUNNERS) == STAGES


def _ray_resources() -> dict | None:
    import sys

    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    try:
        return {k: float(v) for k, v in ray.get_runtime_context().get_assigned_resources().items()}
    except Exception:  # noqa: BLE001 - a driver-side ray.init, not a task
        return None


def _one_line(exc: BaseException) -> str:
    from rigpapr_io.errors import RigPaprError

    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return text if isinstance(exc, RigPaprError) else f"{type(exc).__name__}: {text}"


def run_stage(task: StageTask) -> StageOutcome:
    """Run one stage of one subject (in a worker). A failure of the stage itself is returned as an outcome
    (``ok`` False), not raised: a bad subject fails alone. KeyboardInterrupt (Ctrl-C, SIGTERM during a fit) is
    raised after the stage's checkpoint is written."""
    import json

    from rigpapr_io.atomic import atomic_write_text

    from rigpapr_io.process import tune_process

    tune_process()  # a worker is a program of its own: the allocator and numba choices of the CLI (idempotent)
    t0 = time.perf_counter()
    _reset_peak_rss()
    sp = subject_paths(task.subject, task.out)
    folder = sp.folder
    folder.mkdir(parents=True, exist_ok=True)
    _clean_leftovers(folder)
    logs = folder / "logs"
    logs.mkdir(exist_ok=True)
    pid = os.getpid()
    atomic_write_text(
        folder / RUNNING_FILE,
        json.dumps({"stage": task.stage, "pid": pid, "attempt": task.attempt}),
    )
    try:
        import torch

        torch.set_num_threads(task.threads)
        with (
            open(logs / f"{task.stage}.log", "a", encoding="utf-8") as log,
            contextlib.redirect_stdout(log),
            contextlib.redirect_stderr(log),
        ):
            print(f"--- {task.stage}, attempt {task.attempt}, pid {pid}", flush=True)
            outputs = RUNNERS[task.stage](task, sp)
        seconds = time.perf_counter() - t0
        peak = _peak_rss()
        write_record(
            folder,
            task.stage,
            StageRecord(task.key, seconds, peak, tuple(outputs), task.attempt, pid),
        )
        (logs / f"{task.stage}.error.txt").unlink(missing_ok=True)
        return StageOutcome(
            task.subject.name,
            task.stage,
            True,
            seconds,
            peak,
            pid,
            task.attempt,
            resources=_ray_resources(),
        )
    except Exception as exc:  # noqa: BLE001 - any failure of a subject's stage is that subject's alone
        atomic_write_text(logs / f"{task.stage}.error.txt", traceback.format_exc())
        return StageOutcome(
            task.subject.name,
            task.stage,
            False,
            time.perf_counter() - t0,
            _peak_rss(),
            pid,
            task.attempt,
            _one_line(exc),
        )
    finally:
        with contextlib.suppress(OSError):
            (folder / RUNNING_FILE).unlink()
