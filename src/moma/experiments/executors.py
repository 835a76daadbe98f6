"""Where a sweep's runs execute: in this process, in a local process pool, or on Ray.

Every executor runs the same ``execute_job`` on the same job dicts and every run writes its own
folder of the store, so the same seeds give the same results whatever the executor. An executor
has ``name``, ``workers``, ``threads_per_run``, ``capture`` and ``run(jobs, store, on_outcome)``,
which calls ``on_outcome`` in the driver once per job as each finishes.

Stopping the driver (Ctrl-C, SIGTERM) stops the runs in flight too: each records itself
interrupted (state pending, note interrupted) and the next sweep resumes it from its checkpoint.
Pool workers also stop when the driver dies without a word (SIGKILL, a crash).
"""

from __future__ import annotations

import _thread
import contextlib
import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable

from moma.errors import ConfigError, MomaError
from moma.experiments.jobs import execute_job, record_lost
from moma.experiments.store import Store, pid_alive
from moma.threads import available_cores, configure_threads, threads_per_worker  # noqa: F401  (available_cores: re-exported)

log = logging.getLogger(__name__)

Outcome = dict[str, Any]
EXECUTORS = ("inprocess", "local", "ray")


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


class WorkerStopped(KeyboardInterrupt):
    """SIGTERM in a pool worker: raised where its run is, so the run records itself interrupted."""


_in_job = False  # in a pool worker: whether execute_job is running (a SIGTERM then stops the run)
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WATCH_EVERY_S = 1.0
#: Seconds the driver gives stopped workers to record their runs before it SIGKILLs them.
STOP_GRACE_S = 5.0


def _init_worker(threads: int, driver_pid: int) -> None:
    # One pool worker per core: each keeps to its share of threads, or the workers' torch
    # thread pools oversubscribe the machine and all run slower.
    configure_threads(threads)
    # Stopping is the driver's job: on Ctrl-C it stops the workers with SIGTERM, so a worker
    # ignores SIGINT (a terminal sends it to the whole group) and stops cleanly on SIGTERM.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    _stop_with_parent(driver_pid)


def _on_sigterm(signum, frame) -> None:
    # Once only: a second signal must not cut the run short while it writes its status.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if _in_job:
        raise WorkerStopped(f"signal {signum}")
    os._exit(128 + signum)  # idle between runs: nothing to record


def _pool_job(job: dict) -> Outcome:
    """``execute_job`` in a pool worker; a worker stopped by SIGTERM exits once its run has
    recorded itself interrupted (pending, resumed by the next sweep from its checkpoint)."""
    global _in_job
    _in_job = True
    try:
        return execute_job(job)
    except WorkerStopped:
        os._exit(128 + signal.SIGTERM)
    finally:
        _in_job = False


def _stop_with_parent(driver_pid: int) -> None:
    """SIGTERM this worker when the driver dies, even by SIGKILL, so that no run trains on
    unwatched: prctl(PR_SET_PDEATHSIG) on Linux (the parent is the forkserver, which exits with
    the driver), and everywhere a thread that checks the parent and the driver every second."""
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)

    def watch() -> None:
        while True:
            if os.getppid() != parent or not pid_alive(driver_pid):
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(_WATCH_EVERY_S)

    threading.Thread(target=watch, name="moma-watch-driver", daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor, grace: float = STOP_GRACE_S) -> None:
    """Cancel the queued runs and stop the workers: SIGTERM (each running run marks itself
    interrupted), then SIGKILL for any still alive after ``grace`` seconds."""
    # ProcessPoolExecutor has no public handle on its workers; _processes (pid -> Process) has
    # been there since Python 3.2. shutdown() drops it, so read it first.
    pids = list(getattr(pool, "_processes", None) or {})
    pool.shutdown(wait=False, cancel_futures=True)
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace
    while any(pid_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.02)
    for pid in pids:
        if pid_alive(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


class LocalPoolExecutor:
    """A pool of worker processes on this machine (the default executor).

    workers: default one per core, at most one per core; each worker gets
    ``moma.threads.threads_per_worker(workers)`` torch threads (one by default).
    start_method: "forkserver" (default on Linux: workers fork from a server that has imported
    torch once, so they start fast, and never inherit the driver's threads) or "spawn".
    retries: a run whose worker dies (killed, out of memory, a segfault) is tried again, alone so
    that it cannot take others down with it, up to ``retries`` times (at least once: a broken pool
    does not say which of the runs in flight killed it), then marked failed.

    Workers ignore SIGINT (a terminal's Ctrl-C reaches the whole group): the driver stops them with
    SIGTERM, on which a worker's run records itself interrupted and the worker exits; one still
    alive ``STOP_GRACE_S`` later is killed. A worker whose driver dies stops by itself.
    """

    name = "local"
    capture = True

    def __init__(self, workers: int | None = None, threads_per_run: int | None = None,
                 start_method: str | None = None, retries: int = 1):
        cores = available_cores()
        if workers is not None and workers > cores:
            log.warning("%d workers asked for on %d cores: running %d, one thread each, so that the "
                        "workers never hold more threads than there are cores", workers, cores, cores)
        self.workers = max(1, min(workers or cores, cores))
        self.threads_per_run = threads_per_run or threads_per_worker(self.workers, cores)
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
                initargs=(self.threads_per_run, os.getpid()),
            )
            futures: dict = {}
            try:
                futures = {pool.submit(_pool_job, job): job for job in pending}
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
            except BaseException:  # Ctrl-C, SIGTERM: stop the workers too, or they train on
                _stop_workers(pool)
                _mark_interrupted(store, futures.values())
                raise
            pool.shutdown(wait=True)
        return lost


def _mark_interrupted(store: Store, jobs) -> None:
    """Runs left "running" by a worker that had to be killed: pending, noted interrupted, as a
    worker that stops in time writes them (the next sweep resumes them from their checkpoints)."""
    for job in jobs:
        if store.state(job["run_id"]) == "interrupted":
            store.update_status(job["run_id"], state="pending", note="interrupted")


class RayExecutor:
    """Ray tasks, on a local ``ray.init(num_cpus=workers)`` or on the cluster at ``address``.

    Each run is a task asking for ``cpus_per_run`` CPUs; a task whose worker dies is retried
    ``retries`` times by Ray. The tasks write the store directly, so on a cluster of several
    machines the store must be on a filesystem every node mounts at the same path. Stopping the
    driver stops the tasks through a file in the store (``_ray_job``); one still running after
    ``STOP_GRACE_S`` is force-cancelled.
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
            # ray.init sets a SIGTERM handler of its own (sys.exit); keep the command's, which
            # stops a sweep as Ctrl-C does (moma.cli).
            previous = signal.getsignal(signal.SIGTERM)
            if self.address:
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(num_cpus=self.workers, **kwargs)
            if previous is not None and threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGTERM, previous)
            started_here = True
        refs: dict = {}
        # Written by the driver to stop this sweep's tasks (see _ray_job); one name per sweep.
        stop_file = store.root / f".stop-{uuid.uuid4().hex}"
        try:
            with _ray_keeps_sigterm():
                self._wait_all(ray, [{**job, "stop_file": str(stop_file)} for job in jobs], refs, store, on_outcome)
        except BaseException:  # Ctrl-C, SIGTERM
            _stop_ray_tasks(ray, list(refs), stop_file)
            raise
        finally:
            if started_here:
                ray.shutdown()
            stop_file.unlink(missing_ok=True)
            _mark_interrupted(store, refs.values())  # (none left unless interrupted)

    def _wait_all(self, ray, jobs, refs, store, on_outcome) -> None:
        task = ray.remote(_ray_job).options(num_cpus=self.cpus_per_run, max_retries=self.retries)
        refs.update({task.remote(job): job for job in jobs})
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                job = refs.pop(ref)
                try:
                    on_outcome(ray.get(ref))
                except Exception as err:  # the task died more often than it may be retried
                    on_outcome(record_lost(store, job, f"ray task failed: {type(err).__name__}: {err}"))


def _ray_job(job: dict) -> Outcome:
    """``execute_job`` in a Ray task, stopped by the driver's stop file.

    The driver stops its tasks by writing ``job["stop_file"]`` (in the store, which every node
    mounts): a thread of the task checks for it every ``_WATCH_EVERY_S`` / 4 seconds and then
    interrupts the task as Ctrl-C would (a KeyboardInterrupt, on which the run records itself
    interrupted), and the task returns. ``ray.cancel`` would do the same, but a cancel that meets
    the task's own reply crashes the driver's Ray core worker ("Check failed: it !=
    submissible_tasks_.end() Tried to complete task that was not pending", Ray 2.61: 1 stop in
    about 20 here); the driver force-cancels only a task that has not stopped within its grace.

    The interrupt reaches Python only while SIGINT has a handler, and a worker inherits the
    driver's ignored signals (a driver started in the background of a script, ``moma reproduce
    ... &``, where the shell ignores SIGINT): the task restores Python's. The worker is in a
    process group of its own, so a terminal's Ctrl-C (sent to the foreground group) does not
    reach it.
    """
    stop_file = job.get("stop_file")
    if stop_file and os.path.exists(stop_file):  # queued when the sweep was stopped
        return {"run_id": job["run_id"], "state": "stopped"}
    main = threading.current_thread() is threading.main_thread()
    if main:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if not (main and stop_file):  # nothing to interrupt it with: the driver's grace, then a kill
        return execute_job(job)
    running = threading.Event()
    running.set()
    lock = threading.Lock()

    def watch() -> None:
        while running.is_set():
            if os.path.exists(stop_file):
                with lock:
                    if running.is_set():
                        # Not a real SIGINT (signal.pthread_kill): a Ray worker's main thread
                        # blocks it, and the runs trained on; this is raised at the main thread's
                        # next bytecode, once a blocking call there returns.
                        _thread.interrupt_main()
                return
            time.sleep(_WATCH_EVERY_S / 4)

    threading.Thread(target=watch, name="moma-watch-stop-file", daemon=True).start()
    try:
        return execute_job(job)
    except KeyboardInterrupt:
        if os.path.exists(stop_file):  # the driver's stop: the run has recorded itself interrupted
            return {"run_id": job["run_id"], "state": "interrupted"}
        raise
    finally:
        with lock:
            running.clear()


@contextlib.contextmanager
def _ray_keeps_sigterm():
    """Ray runs signal handlers inside its blocking calls and turns whatever they raise into a
    plain KeyboardInterrupt; raise the SIGTERM handler's own exception instead (moma.cli's
    ``Terminated``: exit 143, not 130)."""
    handler = signal.getsignal(signal.SIGTERM)
    if not callable(handler) or threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def on_sigterm(signum, frame):
        caught.append(signum)
        handler(signum, frame)

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    except KeyboardInterrupt as err:
        if caught and type(err) is KeyboardInterrupt:
            handler(caught[0], None)
        raise
    finally:
        signal.signal(signal.SIGTERM, handler)


def _stop_ray_tasks(ray, refs: list, stop_file, grace: float = STOP_GRACE_S) -> None:
    """Stop the tasks: write the stop file, on which each running task interrupts its run (which
    records itself interrupted) and each queued one returns at once; force-cancel (kill) those
    still running after ``grace`` seconds."""
    with contextlib.suppress(OSError):
        stop_file.touch()
    not_ready = refs
    with contextlib.suppress(Exception):
        _, not_ready = ray.wait(refs, num_returns=len(refs), timeout=grace)
    for ref in not_ready:
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=True)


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
