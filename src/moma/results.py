"""The results tree: the records of finished runs, one file per run, kept with the code.

Every finished run leaves a ``record.json`` in its folder (``moma.training.record`` lists its
fields). ``add_records`` copies records into a results tree, by default the ``results/`` folder
of the repository moma runs from (``./results`` when moma is installed), as
``OUT/<run_id>.json``; ``read_records`` reads a tree back. From the shell::

    moma results add runs/train runs/paper-fig3 [--out results]

A store (``runs/<id>/record.json``), a folder of run folders (``<id>/record.json``), one run
folder or one record file may be given. A record is read and checked first (``read_record``);
one already in the tree under the same run id is replaced when it differs.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Iterable

from moma.errors import ConfigError
from moma.logging import METRICS_JSONL
from moma.training.record import RECORD, checkout_root, read_record, write_record
from moma.training.run import CONFIG, EVALS

__all__ = ["AddedRecords", "add_records", "default_results_dir", "read_record", "read_records"]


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

    def describe(self) -> str:
        line = (f"{self.out_dir}: {len(self.added)} records added, {len(self.replaced)} replaced, "
                f"{len(self.unchanged)} unchanged")
        if self.without_record:
            line += f"; {len(self.without_record)} run folders without a record (not finished) left out"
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


def add_records(stores_or_run_dirs: Iterable[str | os.PathLike], out_dir: str | os.PathLike | None = None) -> AddedRecords:
    """Copy the records of finished runs into the results tree ``out_dir`` (default:
    ``default_results_dir()``), one ``<run_id>.json`` per run, written atomically.

    Every record is read and checked before any is written: a damaged one is a ``DataError``
    naming it, and nothing is copied."""
    out = Path(out_dir) if out_dir is not None else default_results_dir()
    result = AddedRecords(out)
    records: dict[str, tuple[Path, dict[str, Any]]] = {}
    for given in stores_or_run_dirs:
        found, without = find_records(given)
        result.without_record.extend(without)
        for path in found:
            record = read_record(path)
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
            result.replaced.append(run_id)
        else:
            result.added.append(run_id)
        write_record(target, record)
    return result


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
    a.set_defaults(func=_add)


def _add(args) -> int:
    result = add_records(args.paths, args.out)
    print(result.describe())
    for run_id in result.added + result.replaced:
        print(f"  {run_id}.json")
    return 0

