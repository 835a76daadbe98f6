"""A finished run's record: ``record.json``, small, pickle-free, enough to cite the run.

A run folder's owner (``moma.training.run.RunFolder``) writes it once the run is done, for a run
of ``moma.train``, of ``moma train`` or of the experiment runner alike. It holds what decided the
numbers and what they were::

    format, version        "moma.run-record", 1
    run_id                 the runner's id (RunSpec.run_id), or one derived the same way
    algorithm, env, seed   the learner's name, its environment id, its seed
    n_trajectories         the demonstrations it learned from (None: it needs none)
    n_steps                their transitions (None when not known)
    data                   the demonstrations file as given (None: given in memory, or none)
    budget                 {"steps": total, "unit": "updates" | "env steps" | "rounds"} (None: the
                           trainer did not say)
    schedule               the driver's evaluation and checkpoint schedule (None likewise)
    config                 the full resolved config (config.json's)
    spec                   the runner's RunSpec (None for a run started from Python)
    moma                   {"version", "commit", "source_modified"}: the commit and whether
                           src/ differed from it, when moma runs from a git checkout (else None)
    versions               python, torch, gymnasium, stable_baselines3, numpy (None: not installed)
    machine                {"cpu", "cpu_count", "system", "arch", "threads"}: the CPU model, the
                           cores, and ``moma.threads.thread_settings()``
    started, finished      UTC times (ISO 8601) of the run's first start and of its end
    wall_s                 seconds of training on the way to the result (time a killed start
                           spent past its last checkpoint, done again after the resume, is not
                           counted), as the metrics' time column counts
    resumed                whether the last start continued from a checkpoint
    evals                  every evaluation point (evals.jsonl): step, returns, mean, std, se, n
    final                  the final metrics (final_return, best_return, ...)

and, optional (version 1 records without them are records of finished runs)::

    partial                true: a snapshot of a run folder that holds no record.json (a run
                           still going, stopped, or made by a moma from before records), taken by
                           ``moma.results.snapshot_record``; its ``final`` is that of the last
                           evaluation so far, its ``finished`` the time of that evaluation, and
                           fields the folder does not hold are null
    snapshot               with ``partial``: {"checkpoint": whether the folder held a checkpoint
                           (the run can go on from it), "state": the runner's status (running,
                           failed, ...; null when not known), "last_step": the last evaluation's
                           step (null: none yet)}

Numbers that are not finite are written as null (JSON has no NaN). ``read_record`` reads one back,
bounded and checked, with one-line errors naming the file.
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import math
import os
import platform
import re
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping

from moma.errors import DataError

RECORD = "record.json"
FORMAT = "moma.run-record"
VERSION = 1
#: A record larger than this is refused unread (a real one is a few KB: one number per episode).
MAX_BYTES = 4 * 2**20

#: Letters a run id may use: it names a file of the results tree, so no separators, no leading dot.
RUN_ID = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,199}")


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def make_record(
    *,
    run_id: str,
    algorithm: str,
    env: str,
    seed: int,
    config: Mapping[str, Any],
    evals: list[Mapping[str, Any]],
    final: Mapping[str, float],
    wall_s: float,
    started: str,
    resumed: bool = False,
    n_trajectories: int | None = None,
    n_steps: int | None = None,
    data: str | None = None,
    budget: Mapping[str, Any] | None = None,
    schedule: Mapping[str, Any] | None = None,
    spec: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The record of a finished run (the module docstring lists its fields), as plain JSON data."""
    record = {
        "format": FORMAT,
        "version": VERSION,
        "run_id": run_id,
        "algorithm": algorithm,
        "env": env,
        "seed": int(seed),
        "n_trajectories": None if n_trajectories is None else int(n_trajectories),
        "n_steps": None if n_steps is None else int(n_steps),
        "data": None if data is None else str(data),
        "budget": None if budget is None else dict(budget),
        "schedule": None if schedule is None else dict(schedule),
        "config": dict(config),
        "spec": None if spec is None else dict(spec),
        "moma": moma_source(),
        "versions": versions(),
        "machine": machine(),
        "started": started,
        "finished": now(),
        "wall_s": round(float(wall_s), 3),
        "resumed": bool(resumed),
        "evals": [dict(point) for point in evals],
        "final": dict(final),
    }
    return _plain(record)


def run_id_for(algorithm: str, env: str, seed: int, n_trajectories: int | None, identity: Any) -> str:
    """An id for a run that has no RunSpec, made as RunSpec.run_id is: a readable prefix and the
    first 8 hex digits of the SHA-256 of what decides the run (``identity``: its config and budget)."""
    text = json.dumps(_plain(identity), sort_keys=True, separators=(",", ":"), allow_nan=False)
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:8]
    parts = [algorithm, env] + ([f"n{n_trajectories}"] if n_trajectories is not None else []) + [f"s{seed}"]
    slug = "-".join(re.sub(r"[^A-Za-z0-9._-]+", "_", p).strip("_") or "x" for p in parts)
    return f"{slug}-{digest}"


def write_record(path: str | os.PathLike, record: Mapping[str, Any]) -> Path:
    """Write ``record`` atomically, after checking it as ``read_record`` would."""
    from moma.io import atomic_write_text

    path = Path(path)
    check_record(dict(record), path)
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return path


def read_record(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> dict[str, Any]:
    """A run record (a ``record.json``, or a run folder holding one), read and checked.

    Refuses, with a ``DataError`` naming the file: anything but a regular file, a file over
    ``max_bytes`` (read no further), text that is not JSON, and JSON that is not a record of
    this format (a field missing or of the wrong type)."""
    from moma.files import open_regular

    path = Path(path)
    if path.is_dir():
        path = path / RECORD
    with open_regular(path, "run record", f"a {RECORD} that moma wrote") as handle:
        try:
            data = handle.read(max_bytes + 1)
        except OSError as err:
            raise DataError(f"{path}: cannot read it ({err.strerror or err})") from None
    if len(data) > max_bytes:
        raise DataError(f"{path}: more than {max_bytes} bytes, far more than a run record holds "
                        "(read_record's max_bytes raises the limit)")
    try:
        record = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as err:
        raise DataError(f"{path}: truncated or corrupt, not a run record ({err}); write it again from its run "
                        f"folder (moma results add RUN_FOLDER)") from None
    check_record(record, path)
    return record


# (field, the types it may have, what to say it should be); None stands for JSON's null
_FIELDS: tuple[tuple[str, tuple, str], ...] = (
    ("run_id", (str,), "a run id"),
    ("algorithm", (str,), "a string"),
    ("env", (str,), "a string"),
    ("seed", (int,), "an integer"),
    ("n_trajectories", (int, type(None)), "an integer or null"),
    ("n_steps", (int, type(None)), "an integer or null"),
    ("data", (str, type(None)), "a string or null"),
    ("budget", (dict, type(None)), "an object or null"),
    ("schedule", (dict, type(None)), "an object or null"),
    ("config", (dict,), "an object"),
    ("spec", (dict, type(None)), "an object or null"),
    ("moma", (dict,), "an object"),
    ("versions", (dict,), "an object"),
    ("machine", (dict,), "an object"),
    ("started", (str,), "a time"),
    ("finished", (str,), "a time"),
    ("wall_s", (int, float), "a number of seconds"),
    ("resumed", (bool,), "true or false"),
    ("evals", (list,), "a list of evaluation points"),
    ("final", (dict,), "an object of final metrics"),
)


def check_record(record: Any, path: str | os.PathLike) -> None:
    """Raise ``DataError`` (naming ``path`` and the field) unless ``record`` is a record of this format."""

    def bad(what: str) -> DataError:
        return DataError(f"{path}: {what}; not a {FORMAT} {VERSION} that moma wrote (write it again from its run "
                         f"folder with moma results add)")

    if not isinstance(record, dict):
        raise bad(f"holds a JSON {type(record).__name__}, not an object")
    if record.get("format") != FORMAT or record.get("version") != VERSION:
        raise bad(f"format {record.get('format')!r} version {record.get('version')!r}")
    for name, kinds, expected in _FIELDS:
        if name not in record:
            raise bad(f"field '{name}' is missing")
        value = record[name]
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            raise bad(f"field '{name}' is {_kind(value)}, expected {expected}")
    if not RUN_ID.fullmatch(record["run_id"]):
        raise bad(f"run_id {record['run_id']!r} is not a run id (letters, digits, '.', '_', '-')")
    if record["seed"] < 0 or record["wall_s"] < 0:
        raise bad("seed and wall_s must not be negative")
    for i, point in enumerate(record["evals"]):
        where = f"evals[{i}]"
        if not isinstance(point, dict):
            raise bad(f"{where} is {_kind(point)}, expected an object")
        if not isinstance(point.get("step"), int) or isinstance(point.get("step"), bool):
            raise bad(f"{where}.step is {_kind(point.get('step'))}, expected an integer")
        returns = point.get("returns")
        if not isinstance(returns, list) or not returns or not all(_number(r) for r in returns):
            raise bad(f"{where}.returns is not a non-empty list of finite numbers")
        for key, value in point.items():
            if key not in ("step", "returns") and value is not None and not _number(value):
                raise bad(f"{where}.{key} is {_kind(value)}, expected a number")
    for key, value in record["final"].items():
        if value is not None and not _number(value):
            raise bad(f"final.{key} is {_kind(value)}, expected a number or null")
    partial = record.get("partial", False)
    if not isinstance(partial, bool):
        raise bad(f"field 'partial' is {_kind(partial)}, expected true or false")
    snapshot = record.get("snapshot")
    if partial or snapshot is not None:
        if not partial:
            raise bad("field 'snapshot' belongs to a partial record ('partial': true)")
        if not isinstance(snapshot, dict) or not isinstance(snapshot.get("checkpoint"), bool):
            raise bad("a partial record needs 'snapshot': an object whose 'checkpoint' is true or false")
        last = snapshot.get("last_step")
        if last is not None and (not isinstance(last, int) or isinstance(last, bool)):
            raise bad(f"snapshot.last_step is {_kind(last)}, expected an integer or null")
        if snapshot.get("state") is not None and not isinstance(snapshot["state"], str):
            raise bad(f"snapshot.state is {_kind(snapshot['state'])}, expected a string or null")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _kind(value: Any) -> str:
    return "null" if value is None else f"a {type(value).__name__}"


def _plain(obj: Any) -> Any:
    """``obj`` as plain JSON data: tuples as lists, numpy scalars as numbers, NaN and inf as None."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "item"):  # a numpy scalar
        return _plain(obj.item())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"a run record holds plain data; got {type(obj).__name__}")


# -- where the numbers were made -----------------------------------------------------------------


def checkout_root() -> Path | None:
    """The git checkout moma runs from (``ROOT/src/moma``), or None when it is installed."""
    import moma

    package = Path(moma.__file__).resolve().parent
    root = package.parent.parent
    if package.parent.name == "src" and (root / ".git").exists():
        return root
    return None


@functools.lru_cache(maxsize=1)
def moma_source() -> dict[str, Any]:
    """moma's version, and its commit and whether ``src/`` differs from it when moma runs from a
    git checkout (None, never an error, when it does not or git cannot say)."""
    import moma

    commit = modified = None
    root = checkout_root()
    if root is not None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
        try:
            head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                  timeout=10, env=env)
            if head.returncode == 0 and re.fullmatch(r"[0-9a-f]{40,64}", head.stdout.strip()):
                commit = head.stdout.strip()
                status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", "src"],
                                        capture_output=True, text=True, timeout=10, env=env)
                if status.returncode == 0:
                    modified = bool(status.stdout.strip())
        except (OSError, subprocess.SubprocessError):
            pass
    return {"version": moma.__version__, "commit": commit, "source_modified": modified}


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("torch", "gymnasium", "stable_baselines3", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def machine() -> dict[str, Any]:
    from moma.threads import thread_settings

    return {"cpu": cpu_model(), "cpu_count": os.cpu_count(), "system": platform.system(), "arch": platform.machine(),
            "threads": thread_settings()}


@functools.lru_cache(maxsize=1)
def cpu_model() -> str | None:
    """The CPU's model name (/proc/cpuinfo on Linux, else what ``platform`` knows)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as handle:
            for line in handle:
                key, _, value = line.partition(":")
                if key.strip().lower() in ("model name", "hardware", "cpu model") and value.strip():
                    return value.strip()
    except OSError:
        pass
    if sys.platform == "darwin":
        try:
            out = subprocess.run(["sysctl", "-n", "machdep.cpu.brand_string"], capture_output=True, text=True, timeout=5)
            if out.returncode == 0 and out.stdout.strip():
                return out.stdout.strip()
        except (OSError, subprocess.SubprocessError):
            pass
    return platform.processor() or platform.machine() or None
