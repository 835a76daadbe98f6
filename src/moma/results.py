"""The results tree: the records of finished runs, one file per run, kept with the code.

Every finished run leaves a ``record.json`` in its folder (``moma.training.record`` lists its
fields). ``add_records`` copies records into a results tree, by default the ``results/`` folder
of the repository moma runs from (``./results`` when moma is installed), as
``OUT/<run_id>.json``; ``read_records`` reads a tree back. From the shell::

    moma results add runs/train runs/paper-fig3 [--out results]

A store (``runs/<id>/record.json``), a folder of run folders (``<id>/record.json``), one run
folder or one record file may be given. A record is read and checked first (``read_record``);
one already in the tree under the same run id is replaced when it differs.

A run folder that holds no record (a run still going, stopped, or made by a moma from before
records) is left out, unless ``--partial`` is given: then ``snapshot_record`` builds a record of
it from its config.json, spec.json, status.json and evaluations so far, marked ``"partial":
true``. ``--commit HASH`` names the commit the run was made by (a run from a worktree frozen at
that commit)::

    moma results add --partial --commit 0123abcd... runs/long-sweep

A partial record never replaces a finished run's record; a finished run's record replaces its
partial one.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import re
from pathlib import Path
from typing import Any, Iterable

from moma.errors import ConfigError, DataError
from moma.logging import METRICS_JSONL
from moma.training.record import (FORMAT, RECORD, RUN_ID, VERSION, _plain, check_record, checkout_root, machine,
                                  read_record, run_id_for, versions, write_record)
from moma.training.run import CHECKPOINT, CONFIG, EVALS

__all__ = ["AddedRecords", "add_records", "default_results_dir", "read_record", "read_records", "snapshot_record"]

SPEC = "spec.json"
STATUS = "status.json"
FINAL = "final.json"
_COMMIT = re.compile(r"[0-9a-f]{7,64}")


def default_results_dir() -> Path:
    """``results/`` of the git checkout moma runs from, else ``./results``."""
    root = checkout_root()
    return (root if root is not None else Path.cwd()) / "results"


@dataclasses.dataclass
class AddedRecords:
    """What ``add_records`` did, by run id; ``without_record``: run folders that have none (not
    finished, or run by a moma from before records)."""

    out_dir: Path
    added: list[str] = dataclasses.field(default_factory=list)
    replaced: list[str] = dataclasses.field(default_factory=list)
    unchanged: list[str] = dataclasses.field(default_factory=list)
    without_record: list[Path] = dataclasses.field(default_factory=list)
    #: run ids of partial records added or replaced (snapshots of runs without a record)
    partial: list[str] = dataclasses.field(default_factory=list)
    #: run ids whose partial record was not written, the tree holding the finished run's record
    kept_finished: list[str] = dataclasses.field(default_factory=list)

    def describe(self) -> str:
        line = (f"{self.out_dir}: {len(self.added)} records added, {len(self.replaced)} replaced, "
                f"{len(self.unchanged)} unchanged")
        if self.partial:
            line += f" ({len(self.partial)} of them partial: runs not finished)"
        if self.kept_finished:
            line += f"; {len(self.kept_finished)} partial records not written over a finished run's"
        if self.without_record:
            line += (f"; {len(self.without_record)} run folders without a record (not finished) left out "
                     "(--partial records them as they stand)")
        return line


def find_records(path: str | os.PathLike) -> tuple[list[Path], list[Path]]:
    """The record files under ``path`` (a record, a run folder, a folder of run folders, or a store),
    and the run folders found there without one."""
    path = Path(path)
    if path.is_file():
        return [path], []
    if not path.is_dir():
        raise ConfigError(f"{path}: no such store, run folder or record")
    if (path / RECORD).exists():
        return [path / RECORD], []
    found, without = [], []
    for parent in (path / "runs", path):
        if not parent.is_dir():
            continue
        for run_dir in sorted(p for p in parent.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if (run_dir / RECORD).exists():
                found.append(run_dir / RECORD)
            elif _looks_like_a_run(run_dir):
                without.append(run_dir)
        if found or without:
            break
    if not found and not without:
        raise ConfigError(f"{path}: holds no run records: give a store (moma train --out, moma reproduce --out), "
                          f"a run folder, or a {RECORD}")
    return found, without


def _looks_like_a_run(run_dir: Path) -> bool:
    return any((run_dir / name).exists() for name in (CONFIG, EVALS, METRICS_JSONL))


def add_records(stores_or_run_dirs: Iterable[str | os.PathLike], out_dir: str | os.PathLike | None = None, *,
                partial: bool = False, commit: str | None = None) -> AddedRecords:
    """Copy the records of finished runs into the results tree ``out_dir`` (default:
    ``default_results_dir()``), one ``<run_id>.json`` per run, written atomically.

    partial: also record the run folders that hold no record, as they stand
    (``snapshot_record``, with ``commit``); a partial record is not written over a finished
    run's. Every record is read and checked before any is written: a damaged one is a
    ``DataError`` naming it, and nothing is copied."""
    if commit is not None and not partial:
        raise ConfigError("--commit names the commit of runs recorded with --partial; give --partial too "
                          "(a finished run's record holds its own commit)")
    out = Path(out_dir) if out_dir is not None else default_results_dir()
    result = AddedRecords(out)
    records: dict[str, tuple[Path, dict[str, Any]]] = {}
    for given in stores_or_run_dirs:
        found, without = find_records(given)
        if partial:
            snapshots = [(run_dir, snapshot_record(run_dir, commit=commit)) for run_dir in without]
        else:
            result.without_record.extend(without)
            snapshots = []
        for path, record in [*((p, read_record(p)) for p in found), *snapshots]:
            seen = records.get(record["run_id"])
            if seen is not None and seen[1] != record:
                raise ConfigError(f"{path} and {seen[0]}: two different records of run {record['run_id']}; add one of them")
            records[record["run_id"]] = (path, record)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: is a file, not a results folder")
    for run_id, (_, record) in sorted(records.items()):
        target = out / f"{run_id}.json"
        if target.exists():
            try:
                old = read_record(target)
            except Exception:  # a damaged file in the tree is replaced by the good record
                old = None
            if old == record:
                result.unchanged.append(run_id)
                continue
            if old is not None and record.get("partial") and not old.get("partial"):
                result.kept_finished.append(run_id)
                continue
            result.replaced.append(run_id)
        else:
            result.added.append(run_id)
        if record.get("partial"):
            result.partial.append(run_id)
        write_record(target, record)
    return result


def snapshot_record(run_dir: str | os.PathLike, commit: str | None = None) -> dict[str, Any]:
    """A partial record (``"partial": true``, ``moma.training.record``) of a run folder that holds
    no ``record.json``: a run still going, stopped, or made by a moma from before records.

    It is built from what the folder holds: ``config.json`` (the config, and the runner's spec
    and thread settings when there), ``spec.json``, ``status.json``, ``evals.jsonl`` (every
    evaluation so far), the metrics' time at the last evaluation (``wall_s``), ``final.json``
    when the run finished, and whether a checkpoint is there (``snapshot.checkpoint``: the run
    can go on). ``final`` holds the last evaluation's return (``final_return``,
    ``final_return_se``), the best so far and its step (``steps``), or final.json's metrics when
    the runner finished it; ``finished`` is the time the last evaluation was written;
    ``snapshot.state`` is the runner's state (``interrupted`` for a run whose process on this
    host is gone), None for a run without status.json. ``moma.commit`` is ``commit``, the commit the run was made by
    (None: not known); ``versions`` and ``machine`` are those of the process taking the
    snapshot (take it where the run ran), with the run's own thread settings when its
    config.json holds them. The same folder snapshot twice with no evaluation between gives the
    same record. Refuses (``ConfigError``) a folder with a record (add that instead) or without
    a config.json, and a commit that is not a hex hash."""
    from moma.experiments.store import effective_state
    from moma.logging import read_jsonl

    run_dir = Path(run_dir)
    if (run_dir / RECORD).exists():
        raise ConfigError(f"{run_dir}: holds a {RECORD}; add it as it is (moma results add {run_dir})")
    if commit is not None and not _COMMIT.fullmatch(commit.strip().lower()):
        raise ConfigError(f"--commit {commit!r}: not a git commit hash (7 to 64 hex digits)")
    config_file = _read_json(run_dir / CONFIG)
    if config_file is None:
        raise ConfigError(f"{run_dir}: no {CONFIG}; not a run folder moma wrote, or one that never started")
    config = config_file.get("config")
    if not isinstance(config, dict):
        raise DataError(f"{run_dir / CONFIG}: holds no 'config' object; not a config.json that moma wrote")
    spec = _read_json(run_dir / SPEC) or config_file.get("spec")
    status = _read_json(run_dir / STATUS) or {}
    final_file = _read_json(run_dir / FINAL) or {}
    about = spec if isinstance(spec, dict) else {}
    algorithm = str(about.get("algorithm") or config_file.get("learner") or "?")
    env = str(about.get("env") or config_file.get("env_id") or "?")
    seed = int(about.get("seed", config_file.get("seed", 0)))
    n_trajectories = about.get("n_trajectories")
    evals = [p for p in read_jsonl(run_dir / EVALS) if isinstance(p, dict) and "step" in p]
    last = evals[-1] if evals else None
    steps = config.get("steps", config.get("rounds"))
    budget = {"steps": int(steps), "unit": _unit(algorithm)} if isinstance(steps, int) else None
    schedule = config_file.get("schedule") if isinstance(config_file.get("schedule"), dict) else None
    run_id = run_dir.name if RUN_ID.fullmatch(run_dir.name) else run_id_for(
        algorithm, env, seed, n_trajectories, {"config": config, "budget": budget})
    wall_s = 0.0
    if last is not None:
        times = [m["time"] for m in read_jsonl(run_dir / METRICS_JSONL)
                 if isinstance(m.get("step"), int) and m["step"] <= last["step"] and isinstance(m.get("time"), (int, float))]
        wall_s = float(times[-1]) if times else 0.0
    final: dict[str, Any] = {}
    if isinstance(final_file.get("metrics"), dict):
        final = {k: v for k, v in final_file["metrics"].items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    elif last is not None:
        final = {"final_return": last.get("mean"), "final_return_se": last.get("se"),
                 "best_return": max(p.get("mean", float("-inf")) for p in evals), "steps": float(last["step"])}
    started = status.get("started") or status.get("created") or _mtime(run_dir / CONFIG)
    finished = _mtime(run_dir / EVALS) if last is not None else started
    threads = config_file.get("threads")
    where = machine()
    if isinstance(threads, dict):
        where["threads"] = threads
    record = {
        "format": FORMAT, "version": VERSION, "run_id": run_id, "algorithm": algorithm, "env": env, "seed": seed,
        "n_trajectories": None if n_trajectories is None else int(n_trajectories), "n_steps": None,
        "data": None if about.get("data") is None else str(about["data"]), "budget": budget, "schedule": schedule,
        "config": config, "spec": spec if isinstance(spec, dict) else None,
        "moma": {"version": None, "commit": None if commit is None else commit.strip().lower(), "source_modified": None},
        "versions": versions(), "machine": where, "started": str(started), "finished": str(finished),
        "wall_s": round(wall_s, 3), "resumed": bool(status.get("resumed", False)) or int(status.get("starts", 1) or 1) > 1,
        "evals": evals, "final": final, "partial": True,
        "snapshot": {"checkpoint": (run_dir / CHECKPOINT).is_file(), "state": effective_state(status) if status else None,
                     "last_step": None if last is None else int(last["step"])},
    }
    record = _plain(record)
    check_record(record, run_dir)
    return record


def _read_json(path: Path) -> dict[str, Any] | None:
    """A run folder's small JSON file, or None when it is not there; one that does not parse is a
    ``DataError`` naming it."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as err:
        raise DataError(f"{path}: not JSON ({err})") from None
    return data if isinstance(data, dict) else None


def _mtime(path: Path) -> str:
    return _dt.datetime.fromtimestamp(path.stat().st_mtime, _dt.timezone.utc).isoformat(timespec="milliseconds")


def _unit(algorithm: str) -> str | None:
    """The unit of the learner's budget (updates, env steps, rounds), or None for an unknown name."""
    try:
        from moma.algorithms import get_learner

        return str(get_learner(algorithm).unit)
    except Exception:  # a name moma no longer has: the record says it does not know
        return None


def read_records(results_dir: str | os.PathLike | None = None) -> list[dict[str, Any]]:
    """Every record of a results tree (default: ``default_results_dir()``), checked, by run id."""
    root = Path(results_dir) if results_dir is not None else default_results_dir()
    if not root.is_dir():
        raise ConfigError(f"{root}: no such results folder")
    records = [read_record(path) for path in sorted(root.glob("*.json"))]
    return sorted(records, key=lambda r: r["run_id"])


# -- moma results ---------------------------------------------------------------------------------


def register(sub) -> None:
    p = sub.add_parser("results", help="the results tree: records of finished runs",
                       description="Records of finished runs (record.json), gathered in a results tree.")
    s = p.add_subparsers(dest="results_command", metavar="COMMAND", required=True)
    a = s.add_parser("add", help="copy the records of stores or run folders into the results tree",
                     description="Copy each finished run's record.json into the results tree as <run_id>.json.")
    a.add_argument("paths", nargs="+", type=Path, metavar="STORE",
                   help="a store (moma train/reproduce --out), a folder of run folders, a run folder or a record.json")
    a.add_argument("--out", type=Path, default=None,
                   help="the results tree (default: results/ of the repository moma runs from, else ./results)")
    a.add_argument("--partial", action="store_true",
                   help="also record run folders without a record.json (unfinished, or from before records) as they "
                        "stand, marked partial")
    a.add_argument("--commit", default=None, metavar="HASH",
                   help="with --partial: the commit those runs were made by (a run from a worktree frozen at it)")
    a.set_defaults(func=_add)


def _add(args) -> int:
    result = add_records(args.paths, args.out, partial=args.partial, commit=args.commit)
    print(result.describe())
    for run_id in result.added + result.replaced:
        print(f"  {run_id}.json")
    return 0

