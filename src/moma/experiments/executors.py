"""Where a sweep's runs execute: in this process, in a local process pool, or on Ray.

Every executor runs the same ``execute_job`` on the same job dicts and every run writes its own
folder of the store, so the same seeds give the same results whatever the executor. An executor
has ``name``, ``workers``, ``threads_per_run``, ``capture`` and ``run(jobs, store, on_outcome)``,
which calls ``on_outcome`` in the driver once per job as each finishes.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable

from moma.errors import ConfigError, MomaError
from moma.experiments.jobs import execute_job, record_lost
from moma.experiments.store import Store

Outcome = dict[str, Any]
EXECUTORS = ("inprocess", "local", "ray")


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class InProcessExecutor:
    """One run after the other in this process: for tests and debugging (prints reach you)."""

    name = "inprocess"
    workers = 1
    capture = False

    def __init__(self, threads_per_run: int | None = None):
        self.threads_per_run = threads_per_run

    def run(self, jobs: list[dict], store: Store, on_outcome: Callable[[Outcome], None]) -> None:
        for job in jobs:
            on_outcome(execute_job(job))


def _init_worker(threads: int) -> None:
    # One pool worker per core: each keeps to its share of threads, or the workers' torch
    # thread pools oversubscribe the machine and all run slower.
    import torch

    torch.set_num_threads(threads)
    os.environ["OMP_NUM_THREADS"] = str(threads)


class LocalPoolExecutor:
    """A pool of worker processes on this machine (the default executor).

    workers: default one per core; each worker gets cores // workers torch threads.
    start_method: "forkserver" (default on Linux: workers fork from a server that has imported
    torch once, so they start fast, and never inherit the driver's threads) or "spawn".
    retries: a run whose worker dies (killed, out of memory, a segfault) is tried again, alone so
    that it cannot take others down with it, up to ``retries`` times (at least once: a broken pool
    does not say which of the runs in flight killed it), then marked failed.
    """

    name = "local"
    capture = True

    def __init__(self, workers: int | None = None, threads_per_run: int | None = None,
                 start_method: str | None = None, retries: int = 1):
        self.workers = max(1, workers or available_cores())
        self.threads_per_run = threads_per_run or max(1, available_cores() // self.workers)
        methods = multiprocessing.get_all_start_methods()
        self.start_method = start_method or ("forkserver" if "forkserver" in methods else "spawn")
        if self.start_method not in ("forkserver", "spawn"):
            raise ConfigError("the local pool uses the forkserver or spawn start method (fork is unsafe with torch threads)")
        self.retries = retries

    def _context(self):
        ctx = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver":
            ctx.set_forkserver_preload(["torch", "moma.experiments.runner"])
        return ctx

    def run(self, jobs: list[dict], store: Store, on_outcome: Callable[[Outcome], None]) -> None:
        suspects = self._run_pool(jobs, self.workers, store, on_outcome)
        # A dead worker breaks the whole pool and every run in flight with it; run those again one
        # at a time (from their checkpoints) to find which one kills its worker.
        deaths = {job["run_id"]: 1 for job in suspects}
        while suspects:
            job = suspects.pop(0)
            if self._run_pool([job], 1, store, on_outcome):
                deaths[job["run_id"]] += 1
                if deaths[job["run_id"]] > max(1, self.retries):
                    on_outcome(record_lost(store, job, "worker process died (killed by a signal or crashed) while running this run; see its log.txt"))
                else:
                    suspects.insert(0, job)

    def _run_pool(self, jobs, workers, store, on_outcome) -> list[dict]:
        """Run ``jobs``; return those whose worker died (or that were in flight when one did)."""
        lost: list[dict] = []
        pending = list(jobs)
        while pending:
            pool = ProcessPoolExecutor(
                max_workers=min(workers, len(pending)),
                mp_context=self._context(),
                initializer=_init_worker,
                initargs=(self.threads_per_run,),
            )
            try:
                futures = {pool.submit(execute_job, job): job for job in pending}
                pending = []
                not_done = set(futures)
                while not_done:
                    done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                    for fut in done:
                        job = futures[fut]
                        try:
                            on_outcome(fut.result())
                        except BrokenProcessPool:
                            # Runs that never started go back in the queue; those that had
                            # started (status running, process gone) are suspects.
                            if store.state(job["run_id"]) in ("interrupted", "running"):
                                lost.append(job)
                            else:
                                pending.append(job)
                        except Exception as err:  # the job could not be sent or its result read
                            on_outcome(record_lost(store, job, f"{type(err).__name__}: {err}"))
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown(wait=True)
        return lost


class RayExecutor:
    """Ray tasks, on a local ``ray.init(num_cpus=workers)`` or on the cluster at ``address``.

    Each run is a task asking for ``cpus_per_run`` CPUs; a task whose worker dies is retried
    ``retries`` times by Ray. The tasks write the store directly, so on a cluster of several
    machines the store must be on a filesystem every node mounts at the same path.
    """

    name = "ray"
    capture = True

    def __init__(self, address: str | None = None, workers: int | None = None,
                 cpus_per_run: int = 1, retries: int = 1, init_kwargs: dict | None = None):
        self.address = address
        self.workers = max(1, workers or available_cores())
        self.cpus_per_run = cpus_per_run
        self.threads_per_run = cpus_per_run
        self.retries = retries
        self.init_kwargs = init_kwargs or {}

    def run(self, jobs: list[dict], store: Store, on_outcome: Callable[[Outcome], None]) -> None:
        ray = import_ray()
        started_here = False
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": False, **self.init_kwargs}
            if self.address:
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(num_cpus=self.workers, **kwargs)
            started_here = True
        refs: dict = {}
        try:
            task = ray.remote(execute_job).options(num_cpus=self.cpus_per_run, max_retries=self.retries)
            refs = {task.remote(job): job for job in jobs}
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    job = refs.pop(ref)
                    try:
                        on_outcome(ray.get(ref))
                    except Exception as err:  # the task died more often than it may be retried
                        on_outcome(record_lost(store, job, f"ray task failed: {type(err).__name__}: {err}"))
        except BaseException:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
        finally:
            if started_here:
                ray.shutdown()


def import_ray():
    try:
        import ray
    except ImportError:
        raise MomaError("the Ray executor needs Ray: pip install 'moma-il[ray]'") from None
    return ray


def make_executor(executor: str | Any = "local", *, workers: int | None = None,
                  ray_address: str | None = None, retries: int = 1):
    """An executor object from its name (or the object itself, unchanged)."""
    if not isinstance(executor, str):
        return executor
    if executor == "inprocess":
        return InProcessExecutor()
    if executor == "local":
        return LocalPoolExecutor(workers=workers, retries=retries)
    if executor == "ray":
        return RayExecutor(address=ray_address, workers=workers, retries=retries)
    raise ConfigError(f"executor must be one of {EXECUTORS}, got {executor!r}")
