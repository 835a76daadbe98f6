"""The results store: one folder per run, every file written so that a kill corrupts nothing.

Layout of a store folder::

    STORE/
      sweeps.json             the sweeps run into this store: figure, scale, run ids
      runs/<run_id>/
        spec.json             the RunSpec (written once)
        status.json           state, timestamps, host, pid, starts, error, traceback (atomic)
        config.json           the trainer's resolved config (atomic; see RunContext.config)
        metrics.jsonl         the metrics stream, one JSON object a line (moma.logging)
        metrics.csv           the same, one step,time,key,value row per value
        events.out.tfevents.* TensorBoard (``tensorboard --logdir STORE``)
        evals.jsonl           evaluation points: step, returns, mean, std, se, n
        checkpoint.pt         the trainer's last checkpoint (atomic)
        policy.zip | .pt      the final policy (atomic): a MomaPolicy or SB3 zip, else torch.save
        record.json           the run's record (moma.training.record; atomic, written before final.json)
        final.json            the trainer's final metrics (atomic, written before "complete")
        log.txt               the run's log: starts, resumes, output, traceback
      runs/.<run_id>.lock     the run's lock (moma.training.run.RunLock), beside its folder
      report/                 report.md, index.html and the plots (moma report STORE)

States: ``pending`` (planned), ``running``, ``complete`` (final.json is on disk), ``failed``
(error and traceback recorded). ``complete`` is written last, atomically, so a run that says
complete has all its files; a ``running`` run whose process is gone (``interrupted``) resumes
from its checkpoint when the sweep is run again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import fcntl
import json
import os
import socket
from pathlib import Path
from typing import Any, Iterator

from moma.experiments.spec import RunSpec
from moma.io import atomic_write_json
from moma.logging import read_jsonl
from moma.training.run import CHECKPOINT, CONFIG, EVALS, POLICY, POLICY_ZIP, RECORD  # noqa: F401  (the run folder's files)

STATES = ("pending", "running", "complete", "failed")

# The runner's own files; the run folder's are moma.training.run's.
SPEC = "spec.json"
STATUS = "status.json"
FINAL = "final.json"
LOG = "log.txt"
SWEEPS = "sweeps.json"


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


@dataclasses.dataclass
class RunRecord:
    """What the store knows of one run; ``state`` is ``interrupted`` for a dead ``running`` run."""

    run_id: str
    run_dir: Path
    spec: RunSpec | None
    status: dict[str, Any]
    state: str
    final: dict[str, float] | None = None
    evals: list[dict[str, Any]] = dataclasses.field(default_factory=list)


class Store:
    """A results store rooted at ``root`` (created on first write)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root).resolve()
        self.runs_dir = self.root / "runs"

    def run_dir(self, run_id: str) -> Path:
        return self.runs_dir / run_id

    def add(self, spec: RunSpec) -> Path:
        """Make the run's folder, with its spec and a ``pending`` status unless it has them."""
        run_dir = self.run_dir(spec.run_id)
        run_dir.mkdir(parents=True, exist_ok=True)
        if _read_json(run_dir / SPEC) is None:
            atomic_write_json(run_dir / SPEC, spec.to_dict())
        if self.status(spec.run_id) is None:
            atomic_write_json(run_dir / STATUS, {"run_id": spec.run_id, "state": "pending", "created": now(), "starts": 0})
        return run_dir

    def status(self, run_id: str) -> dict[str, Any] | None:
        return _read_json(self.run_dir(run_id) / STATUS)

    def update_status(self, run_id: str, **fields: Any) -> dict[str, Any]:
        """Merge ``fields`` into the status and write it atomically (``updated`` is set)."""
        status = self.status(run_id) or {"run_id": run_id, "created": now(), "starts": 0}
        status.update(fields, updated=now())
        atomic_write_json(self.run_dir(run_id) / STATUS, status)
        return status

    def state(self, run_id: str) -> str | None:
        return effective_state(self.status(run_id))

    def run_ids(self) -> list[str]:
        if not self.runs_dir.is_dir():
            return []
        return sorted(p.name for p in self.runs_dir.iterdir() if p.is_dir() and not p.name.startswith("."))

    def record(self, run_id: str, with_results: bool = True) -> RunRecord | None:
        """The run's spec, status and (when complete) results; None when it cannot be read yet."""
        run_dir = self.run_dir(run_id)
        status = self.status(run_id)
        spec_dict = _read_json(run_dir / SPEC)
        if status is None or spec_dict is None:
            return None
        try:
            spec = RunSpec.from_dict(spec_dict)
        except Exception:
            spec = None
        state = effective_state(status)
        rec = RunRecord(run_id, run_dir, spec, status, state)
        if with_results and state == "complete":
            final = _read_json(run_dir / FINAL)
            rec.final = final.get("metrics", {}) if isinstance(final, dict) else None
            rec.evals = read_jsonl(run_dir / EVALS)
        return rec

    def records(self, with_results: bool = True) -> Iterator[RunRecord]:
        for run_id in self.run_ids():
            rec = self.record(run_id, with_results)
            if rec is not None:
                yield rec

    def add_sweep(self, figure: str | None, scale: str | None, run_ids: list[str]) -> None:
        """Note a sweep (its figure, scale and runs) in ``sweeps.json``, merging with earlier ones."""
        path = self.root / SWEEPS
        with _file_lock(self.root / ".sweeps.lock"):
            sweeps = _read_json(path) or []
            for sweep in sweeps:
                if sweep.get("figure") == figure and sweep.get("scale") == scale:
                    sweep["runs"] = sorted(set(sweep["runs"]) | set(run_ids))
                    sweep["updated"] = now()
                    break
            else:
                sweeps.append({"figure": figure, "scale": scale, "runs": sorted(run_ids), "updated": now()})
            atomic_write_json(path, sweeps)

    def sweeps(self) -> list[dict[str, Any]]:
        sweeps = _read_json(self.root / SWEEPS)
        return sweeps if isinstance(sweeps, list) else []


def effective_state(status: dict[str, Any] | None) -> str | None:
    """The state, with ``running`` read as ``interrupted`` when its process on this host is gone."""
    if status is None:
        return None
    state = status.get("state")
    if state == "running" and status.get("host") == socket.gethostname():
        pid = status.get("pid")
        if isinstance(pid, int) and not pid_alive(pid):
            return "interrupted"
    return state


@contextlib.contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _read_json(path: Path) -> Any:
    """The file's JSON, or None when it is missing or unreadable (never raises)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie (killed, not yet reaped) is gone for our purposes.
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().split(") ", 1)[1][:1] != "Z"
    except (OSError, IndexError):
        return True
