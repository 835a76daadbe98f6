"""One run, in whichever process runs it: ``execute_job`` takes the run's lock, writes its status,
opens its folder (``RunContext.open``: resumed from its checkpoint, or afresh), calls its trainer
and records its result or its failure. It never raises for a trainer's error: the error and
traceback go to status.json and log.txt and the sweep goes on. Executors
(``moma.experiments.executors``) send it plain dicts (``make_job``).

The folder itself (the lock, resuming, closing, the checkpoint, record.json) is
``moma.training.run.RunFolder``'s; what the runner adds is status.json, log.txt and final.json.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import socket
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from moma.experiments import store as S
from moma.experiments.registry import resolve_target, trainer_target
from moma.experiments.spec import RunSpec
from moma.experiments.store import Store
from moma.io import atomic_write_json
from moma.training.run import RunLock, check_run_dir, empty_run_dir


def make_job(spec: RunSpec, store: Store, num_threads: int | None = None, capture: bool = True,
             trusted: bool = False, overwrite: bool = False, device: str = "cpu") -> dict[str, Any]:
    """The picklable description of one run that executors hand to ``execute_job``.

    trusted: a run whose spec pins its data file's SHA-256 (``trusted="sha256:..."``, the paper's
    figures) reads the file whatever its digest (``moma reproduce --trusted``). The spec, and so
    the run's id and folder, stay as they are: the same run, allowed to read another file.
    overwrite: start the run over (its folder emptied, once its lock is held) even when complete.
    device: where the learner's networks run ("cpu", "cuda", "auto"); not part of the spec or id.
    """
    return {
        "spec": spec.to_dict(),
        "run_id": spec.run_id,
        "target": trainer_target(spec.algorithm),
        "store": str(store.root),
        "num_threads": num_threads,
        "capture": capture,
        "trusted": bool(trusted),
        "overwrite": bool(overwrite),
        "device": str(device),
    }


def execute_job(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job to completion or failure; return an outcome dict (never raises for the trainer).

    State ``busy``: another process holds the run's lock (nothing was changed); ``complete`` with
    ``skipped``: it was complete already (and not to be overwritten)."""
    spec = RunSpec.from_dict(job["spec"])
    store = Store(job["store"])
    run_id = spec.run_id
    run_dir = check_run_dir(store.run_dir(run_id), overwrite=bool(job.get("overwrite")))
    lock = RunLock(run_dir)
    if not lock.acquire():
        return {"run_id": run_id, "state": "busy", "error": str(lock.busy())}
    try:
        if job.get("overwrite") and run_dir.is_dir():
            empty_run_dir(run_dir)
        store.add(spec)
        status = store.status(run_id) or {}
        if status.get("state") == "complete":
            return {"run_id": run_id, "state": "complete", "skipped": True}
        return _execute_locked(job, spec, store, run_dir, status, lock)
    finally:
        lock.release()


def _execute_locked(job, spec: RunSpec, store: Store, run_dir: Path, status: dict, lock: RunLock) -> dict[str, Any]:
    run_id = spec.run_id
    threads = job.get("num_threads")
    if threads:
        from moma.threads import configure_threads

        configure_threads(int(threads))
    log = _run_log(run_dir, run_id)
    starts = int(status.get("starts", 0)) + 1
    t0 = time.time()
    ctx = None
    stopping = False
    try:
        from moma.experiments.context import RunContext

        # A checkpoint that cannot be loaded safely fails the run with what to do: starting over
        # would silently throw away its work.
        ctx = RunContext.open(run_dir, lock=lock, log=log, spec=spec, num_threads=threads)
        ctx.device = job.get("device", "cpu")
        store.update_status(
            run_id,
            state="running",
            started=S.now(),
            finished=None,
            host=socket.gethostname(),
            pid=os.getpid(),
            starts=starts,
            resumed=ctx.resumed,
            error=None,
            traceback=None,
            note=None,
        )
        log.info("start %d of %s (%s)%s", starts, run_id, job["target"], ", resuming from checkpoint" if ctx.resumed else "")
        fn = resolve_target(job["target"])
        trainer_spec = spec
        if job.get("trusted") and isinstance(spec.trusted, str):
            log.info("reading %s whatever its SHA-256 (the spec pins %s; trusted by the sweep)", spec.data, spec.trusted)
            trainer_spec = dataclasses.replace(spec, trusted=True)
        with _captured(run_dir, job.get("capture", True)):
            result = fn(trainer_spec, ctx)
        final = _final_metrics(result, job["target"])
        ctx.finish(final)  # the metrics closed, record.json written
        duration = time.time() - t0
        # final.json first, then the status: a run that says "complete" has its results.
        atomic_write_json(run_dir / S.FINAL, {"run_id": run_id, "metrics": final, "duration_s": duration})
        store.update_status(run_id, state="complete", finished=S.now(), duration_s=duration)
        log.info("complete in %.1fs: %s", duration, final)
        return {"run_id": run_id, "state": "complete", "metrics": final, "duration_s": duration}
    except Exception as err:
        tb = traceback.format_exc()
        error = f"{type(err).__name__}: {err}"
        log.error("failed: %s\n%s", error, tb)
        store.update_status(run_id, state="failed", finished=S.now(), duration_s=time.time() - t0, error=error, traceback=tb)
        return {"run_id": run_id, "state": "failed", "error": error}
    except BaseException:  # KeyboardInterrupt, SystemExit: leave it to resume next time
        log.warning("interrupted")
        store.update_status(run_id, state="pending", note="interrupted")
        stopping = True
        raise
    finally:
        if ctx is not None:  # a stopping run promptly: the driver kills a worker slow to stop
            with contextlib.suppress(Exception):
                ctx.close(stopping=stopping)  # a complete run's checkpoint goes; the lock stays the caller's
        for handler in list(log.handlers):
            handler.close()
            log.removeHandler(handler)


def record_lost(store: Store, job: dict[str, Any], error: str) -> dict[str, Any]:
    """Mark a run failed from the driver, when its worker died or its task could not run."""
    store.update_status(job["run_id"], state="failed", finished=S.now(), error=error, traceback=None)
    return {"run_id": job["run_id"], "state": "failed", "error": error}


def _final_metrics(result: Any, target: str) -> dict[str, float]:
    if result is None:
        return {}
    if not isinstance(result, dict):
        raise TypeError(f"{target} returned {type(result).__name__}; a trainer returns a dict of final metrics")
    final = {}
    for key, value in result.items():
        try:
            final[str(key)] = float(value)
        except (TypeError, ValueError):
            raise TypeError(f"{target}: final metric {key!r} is {type(value).__name__}, not a number") from None
    return final


class _RunLogHandler(logging.FileHandler):
    """log.txt. A write that fails (a full disk) is said once, in one line, instead of logging's
    ``--- Logging error ---`` traceback at every record; the run's own error says the rest."""

    said = False

    def handleError(self, record: logging.LogRecord) -> None:
        if not self.said:
            self.said = True
            err = sys.exc_info()[1]
            print(f"moma: cannot write {self.baseFilename} ({getattr(err, 'strerror', None) or err}); "
                  "the run's log stops here", file=sys.stderr)


def _run_log(run_dir: Path, run_id: str) -> logging.Logger:
    log = logging.getLogger(f"moma.run.{run_id}")
    log.setLevel(logging.INFO)
    log.propagate = False
    handler = _RunLogHandler(run_dir / S.LOG, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    return log


@contextlib.contextmanager
def _captured(run_dir: Path, capture: bool):
    """Send the trainer's prints to log.txt, so workers do not write over the progress bar."""
    if not capture:
        yield
        return
    with open(run_dir / S.LOG, "a", encoding="utf-8", buffering=1) as out:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            yield
