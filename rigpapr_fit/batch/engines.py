"""Where stage tasks run: the embedded ``local`` engine (a pool of worker processes on this machine) and the
``ray`` engine (tasks on an existing Ray cluster). Both run :func:`.stages.run_stage`; neither has a server of
its own. The runner (:mod:`.runner`) talks to them through three calls: ``submit(task) -> handle``,
``wait(handles, timeout) -> [(handle, outcome | WorkerDied)]`` and ``stop(handles)``."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
from dataclasses import dataclass

from rigpapr_io.errors import InputError

from .stages import StageTask, run_stage

__all__ = ["WorkerDied", "LocalEngine", "RayEngine", "make_engine"]


@dataclass(frozen=True)
class WorkerDied:
    """A task's worker process died under it (killed, out of memory, pre-empted); ``detail`` says how."""

    detail: str


def _init_worker(threads: int) -> None:
    """A local worker: its own process group (a Ctrl-C at the terminal reaches the runner, which stops the
    workers' tasks cleanly itself) and ``threads`` threads for torch, OpenMP and numba."""
    os.setpgid(0, 0)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = str(threads)


class LocalEngine:
    """``workers`` worker processes on this machine, each a one-process ``ProcessPoolExecutor`` (spawned, so
    nothing of the runner's state is shared), reused from task to task. A worker that dies fails only the task it
    was running (the runner retries it) and is replaced; the other workers keep going."""

    name = "local"

    def __init__(self, workers: int, threads: int = 1):
        if workers < 1:
            raise InputError(f"--workers: expected at least 1, got {workers}")
        self.workers, self.threads = workers, threads
        self._ctx = multiprocessing.get_context("spawn")
        self._slots: list = [None] * workers
        self._busy: dict = {}  # future -> slot index

    @property
    def capacity(self) -> int:
        return self.workers

    def _pool(self, i: int):
        if self._slots[i] is None:
            self._slots[i] = cf.ProcessPoolExecutor(
                1, mp_context=self._ctx, initializer=_init_worker, initargs=(self.threads,)
            )
        return self._slots[i]

    def submit(self, task: StageTask):
        free = next(i for i in range(self.workers) if i not in self._busy.values())
        fut = self._pool(free).submit(run_stage, task)
        self._busy[fut] = free
        return fut

    def wait(self, handles, timeout: float):
        done, _ = cf.wait(list(handles), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        out = []
        for fut in done:
            slot = self._busy.pop(fut)
            try:
                out.append((fut, fut.result()))
            except cf.process.BrokenProcessPool as exc:
                self._slots[slot].shutdown(wait=False, cancel_futures=True)
                self._slots[slot] = None  # a fresh worker next time
                out.append((fut, WorkerDied(f"worker process died ({exc})")))
        return out

    def stop(self, handles, running_pids) -> None:
        """Ask the running tasks to stop at their next safe point (SIGINT: a fit writes its checkpoint) and wait."""
        for pid in running_pids:
            try:
                os.kill(pid, signal.SIGINT)
            except (ProcessLookupError, PermissionError):
                pass
        if handles:
            cf.wait(list(handles), timeout=120)

    def close(self) -> None:
        for i, pool in enumerate(self._slots):
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
                self._slots[i] = None


class RayEngine:
    """Tasks on a Ray cluster: ``address`` "auto" (a cluster started with ``ray start``), "ray://host:port" (Ray
    Client) or None (an existing ``ray.init()`` of this process, else a local one). Each stage asks for its
    manifest resources (``num_cpus``, ``num_gpus``); a task whose worker dies is re-run by Ray itself up to
    ``retries`` times (``max_retries``), and an error of the stage is an outcome, never retried."""

    name = "ray"

    def __init__(
        self, address: str | None, retries: int, threads: int = 1, resources=None, num_cpus=None
    ):
        try:
            import ray
        except ImportError:
            raise InputError(
                "--engine ray needs Ray: pip install 'rigpapr[ray]' (or pip install ray)"
            ) from None
        self.ray, self.retries, self.threads = ray, retries, threads
        self.resources = resources or (lambda stage: None)
        self._owns = False
        if not ray.is_initialized():
            kw = {"address": address} if address else {"num_cpus": num_cpus}
            env = {
                "OMP_NUM_THREADS": str(threads),
                "MKL_NUM_THREADS": str(threads),
                "NUMBA_NUM_THREADS": str(threads),
            }
            ray.init(
                **kw,
                runtime_env={"env_vars": env},
                log_to_driver=False,
                include_dashboard=False,
                configure_logging=False,
            )
            self._owns = True
        self._remote = ray.remote(run_stage)

    @property
    def capacity(self) -> int:
        """Tasks worth keeping in flight: Ray queues the rest itself; the cluster's CPUs (at least 1)."""
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def submit(self, task: StageTask):
        r = self.resources(task.stage)
        opts = {"max_retries": self.retries, "retry_exceptions": False}
        if r is not None:
            opts.update(num_cpus=r.num_cpus, num_gpus=r.num_gpus)
        return self._remote.options(**opts).remote(task)

    def wait(self, handles, timeout: float):
        ray = self.ray
        handles = list(handles)
        if not handles:
            return []
        done, _ = ray.wait(handles, num_returns=1, timeout=timeout)
        out = []
        for ref in done:
            try:
                out.append((ref, ray.get(ref)))
            except (
                ray.exceptions.WorkerCrashedError,
                ray.exceptions.NodeDiedError,
                ray.exceptions.LocalRayletDiedError,
                ray.exceptions.OutOfMemoryError,
            ) as exc:
                out.append(
                    (
                        ref,
                        WorkerDied(
                            f"{type(exc).__name__} after {self.retries} retries: "
                            f"{str(exc).splitlines()[0] if str(exc) else ''}"
                        ),
                    )
                )
            except ray.exceptions.TaskCancelledError:
                out.append((ref, WorkerDied("cancelled")))
            except (
                ray.exceptions.RayTaskError
            ) as exc:  # KeyboardInterrupt or a bug outside the stage
                out.append((ref, WorkerDied(f"task raised: {str(exc).splitlines()[0]}")))
        return out

    def stop(self, handles, running_pids) -> None:
        for ref in handles:
            self.ray.cancel(ref)
        if handles:
            self.ray.wait(list(handles), num_returns=len(handles), timeout=120)

    def close(self) -> None:
        if self._owns:
            self.ray.shutdown()


def make_engine(
    name: str,
    *,
    workers: int | None,
    threads: int,
    retries: int,
    ray_address: str | None,
    resources=None,
):
    """``"local"`` with ``workers`` processes (default: the cores divided by ``threads``) or ``"ray"``."""
    if name == "local":
        cores = (
            len(os.sched_getaffinity(0))
            if hasattr(os, "sched_getaffinity")
            else (os.cpu_count() or 1)
        )
        return LocalEngine(workers or max(1, cores // max(1, threads)), threads)
    if name == "ray":
        return RayEngine(ray_address, retries, threads, resources, num_cpus=workers)
    raise InputError(f"--engine: unknown engine {name!r}; expected 'local' or 'ray'")
