"""A run's folder and its one owner: the lock, opening, resuming, closing, cleaning up, the record.

``RunFolder`` is what every run writes through, whether started from Python (``moma.train``),
from ``moma train`` or by the experiment runner (whose ``RunContext`` adds the run's spec, its
status and ``final.json``):

- ``metrics.csv`` / ``metrics.jsonl`` / TensorBoard events (``logger``, ``moma.logging``);
- ``evals.jsonl``: one line per evaluation (``record_eval``), fsynced;
- ``checkpoint.pt``: everything needed to continue, written atomically and loaded with
  ``weights_only=True`` (``moma.training.state``), with the metric and evaluation counts so that a
  resumed run drops what was logged after it and logs it again exactly once;
- ``config.json``, ``policy.zip`` / ``policy.pt``, and ``record.json`` once the run is done
  (``moma.training.record``).

``RunFolder.open`` takes the run's lock, a file beside the folder (``PARENT/.NAME.lock``, so that
emptying or removing the folder never drops it) held with ``flock`` until ``close``: a second
process on the same folder, from Python or the CLI, with or without overwriting, is refused
with ``RunBusy`` before it touches anything, and a killed process never leaves a stale lock.
Under the lock it empties the folder when told to overwrite, removes the temporary files of
atomic writes that a killed process left, and resumes from the checkpoint or starts afresh.
``finish(metrics)`` writes the record; ``close`` closes the metrics (promptly when the run is
stopping), drops the checkpoint of a finished run and releases the lock.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import math
import os
import shutil
import stat
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from moma.errors import ConfigError, DataError
from moma.io import as_json, atomic_write_json
from moma.logging import STOPPING_CLOSE_S, MetricsLogger, truncate_lines
from moma.training.record import RECORD, make_record, now, run_id_for, write_record

CHECKPOINT = "checkpoint.pt"
EVALS = "evals.jsonl"
CONFIG = "config.json"
POLICY_ZIP = "policy.zip"  # a MomaPolicy (moma.load_policy) or an SB3 model (moma.experts.load_expert)
POLICY = "policy.pt"
__all__ = ["CHECKPOINT", "CONFIG", "EVALS", "POLICY", "POLICY_ZIP", "RECORD", "RunBusy", "RunFolder", "RunLock"]


class RunBusy(ConfigError):
    """Another process holds the run's folder (its lock)."""


class RunLock:
    """The lock of one run folder: an exclusive ``flock`` on ``PARENT/.NAME.lock``.

    It lives beside the folder, so that it exists before the folder does and survives the folder
    being emptied or removed; the holder's pid is written into it, for the message of the process
    it refuses. An ``flock`` dies with its process: a killed run leaves no stale lock.
    """

    def __init__(self, run_dir: str | os.PathLike):
        run_dir = Path(os.path.abspath(run_dir))
        self.run_dir = run_dir
        self.path = run_dir.parent / f".{run_dir.name}.lock"
        self.holder: str | None = None  # the pid written by the process holding it, when refused
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> bool:
        """Take the lock without waiting; False when another process holds it."""
        import fcntl

        if self._fd is not None:
            return True
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # O_NOFOLLOW: a link planted in the lock's place is refused, never written through
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as err:
            what = "is a symbolic link; remove it" if err.errno == errno.ELOOP else f"cannot be made ({err.strerror or err})"
            raise ConfigError(f"{self.path}: the lock of run folder {self.run_dir} {what}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or None
            os.close(fd)
            return False
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._fd = fd
        return True

    def release(self) -> None:
        import fcntl

        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def busy(self) -> RunBusy:
        """The error for a process that found the lock held."""
        pid = f" (pid {self.holder})" if self.holder else ""
        return RunBusy(f"{self.run_dir}: another process{pid} is running this run; nothing was changed. Wait for it "
                       f"to end or stop it, then run again (its lock: {self.path})")

    def __enter__(self) -> "RunLock":
        if not self.acquire():
            raise self.busy()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def check_run_dir(run_dir: str | os.PathLike, overwrite: bool = False) -> Path:
    """``run_dir`` as a run can use it, or a ``ConfigError`` that says what is wrong and what to do.

    A file, a dangling symbolic link, or (when overwriting) a symbolic link are refused: emptying
    a folder through a link would remove files of a folder that was not named."""
    path = Path(run_dir)
    if path.is_symlink():
        target = os.readlink(path)
        if not path.exists():
            raise ConfigError(f"{path}: is a symbolic link to {target!r}, which does not exist; remove the link, or "
                              "create the folder it names")
        if overwrite:
            raise ConfigError(f"{path}: is a symbolic link to {target!r}; overwriting does not empty a folder through "
                              "a link: give the folder it names, or remove the link")
    try:
        info = path.stat()
    except FileNotFoundError:
        return path
    except NotADirectoryError:
        raise ConfigError(f"{path}: a part of this path is a file, not a folder; give another run folder") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot use it as a run folder ({err.strerror or err})") from None
    if not stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{path}: is a file, not a folder; a run writes into a folder of its own: give a path "
                          "that does not exist yet (it is made) or a folder")
    return path


def empty_run_dir(run_dir: Path) -> None:
    """Remove everything in ``run_dir`` (the folder itself stays). Call with its lock held."""
    for entry in run_dir.iterdir():
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def _make_dir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ConfigError(f"{path}: a part of this path is a file, not a folder; give another run folder") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot make the run folder ({err.strerror or err})") from None


class RunFolder:
    """One run's folder. ``checkpoint``: the payload loaded from an earlier start (or None).

    run_dir: the folder; logger: its ``MetricsLogger``; log: a ``logging.Logger`` (log.txt when
    the runner made it); resumed: True when ``checkpoint`` is given. Made by ``open`` (which
    takes the lock); constructed directly, it is a folder without a lock (for tests and tools).
    """

    #: Files written atomically by the folder's owner, whose temporaries (``.NAME.*.tmp``) a
    #: killed write leaves behind; the next start removes them.
    atomic_files: tuple[str, ...] = (CHECKPOINT, CONFIG, POLICY, POLICY_ZIP, RECORD)

    def __init__(self, run_dir: str | os.PathLike, logger: MetricsLogger, log: logging.Logger, checkpoint: dict[str, Any] | None):
        self.run_dir = Path(run_dir)
        self.checkpoint_path = self.run_dir / CHECKPOINT
        self.policy_path = self.run_dir / POLICY
        self.logger = logger
        self.log = log
        self._checkpoint = checkpoint
        self._n_evals = int(checkpoint["evals"]) if checkpoint else 0
        self.resumed = checkpoint is not None
        # the record's clock and first start go on from the checkpoint, as the metrics' time does
        wall = (checkpoint.get("wall_s", checkpoint.get("logger", {}).get("time", 0.0)) if checkpoint else 0.0)
        self._t0 = time.time() - float(wall)
        self._started = (checkpoint or {}).get("started") or now()
        self._config: dict[str, Any] | None = None
        #: what the record says of the run (``describe_run``)
        self.run_info: dict[str, Any] = {}
        self._lock: RunLock | None = None
        self.finished = False
        self._closed = False

    @classmethod
    def open(cls, run_dir: str | os.PathLike, *, resume: bool = True, overwrite: bool = False,
             log: logging.Logger | None = None, lock: RunLock | None = None, **extra: Any) -> "RunFolder":
        """The folder ready to write, its lock held until ``close``.

        resume: continue from the checkpoint when there is one (else start afresh: the metrics and
        evaluations are emptied). overwrite: empty the folder first. lock: a ``RunLock`` of this
        folder that the caller already holds (and releases); otherwise ``open`` takes one, and a
        folder held by another process is a ``RunBusy`` error, before anything is changed.
        ``extra``: more arguments of the class (a ``RunContext``'s spec).
        """
        run_dir = check_run_dir(run_dir, overwrite)
        own = lock is None
        if own:
            lock = RunLock(run_dir)
            if not lock.acquire():
                raise lock.busy()
        try:
            if overwrite and run_dir.is_dir():
                empty_run_dir(run_dir)
            _make_dir(run_dir)
            remove_temporaries(run_dir, cls.atomic_files)
            (run_dir / RECORD).unlink(missing_ok=True)  # a run started again is not finished
            checkpoint = load_checkpoint_file(run_dir / CHECKPOINT) if resume else None
            if checkpoint is not None:
                logger = MetricsLogger(run_dir, resume=checkpoint["logger"])
                truncate_lines(run_dir / EVALS, int(checkpoint["evals"]))
            else:  # afresh: an earlier checkpoint would resume a later start into these emptied files
                (run_dir / CHECKPOINT).unlink(missing_ok=True)
                logger = MetricsLogger(run_dir, fresh=True)
                (run_dir / EVALS).unlink(missing_ok=True)
            folder = cls(run_dir=run_dir, logger=logger, log=log or logging.getLogger("moma.train"), checkpoint=checkpoint, **extra)
        except BaseException:
            if own:
                lock.release()
            raise
        folder._lock = lock if own else None
        return folder

    # -- configuration ---------------------------------------------------------------------

    def write_config(self, config: Mapping[str, Any], about: Mapping[str, Any] | None = None, name: str = "run") -> None:
        """Record the run's resolved config. On a resume it is checked against the config the run
        started with: a field whose value differs (a default changed since) is a ``ConfigError``,
        since the resumed run would mix two configs; a field that is new since the run started
        takes its default, with a warning in the run's log. A field the run started under a name
        ``moma.config.VOCABULARY`` has replaced since is compared under its new name (and written
        under it). A config.json that cannot be read (cut short, or not moma's) is a ``DataError``
        saying so."""
        from moma.config import saved_under_new_names

        path = self.run_dir / CONFIG
        current = as_json(dict(config))
        if self.resumed and path.exists():
            owner = self.run_info.get("algorithm") or dict(about or {}).get("learner")
            started = saved_under_new_names(_started_config(path), current, owner)
            changed = {k: (started[k], current[k]) for k in started.keys() & current.keys() if started[k] != current[k]}
            if changed:
                detail = "; ".join(f"{k}: {old!r} then, {new!r} now" for k, (old, new) in sorted(changed.items()))
                raise ConfigError(
                    f"{path}: run {name} was started with another config ({detail}); a default has "
                    "changed since, and resuming would mix the two. Give another store (--out) or remove the run's folder."
                )
            added = sorted(current.keys() - started.keys())
            if added:
                self.log.warning("config fields new since this run started, taking their defaults: %s",
                                 ", ".join(f"{k}={current[k]!r}" for k in added))
        atomic_write_json(path, {**dict(about or {}), "config": dict(config)})
        self._config = current

    def describe_run(self, **fields: Any) -> None:
        """What the run's record says of it: algorithm, env, seed, n_trajectories, n_steps, data,
        budget, schedule, spec, run_id (``moma.training.record``); later calls add or replace."""
        self.run_info.update(fields)

    # -- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, state: Any) -> None:
        """Save ``state`` (tensors, numpy arrays, plain data) atomically, with the metrics and
        evaluations logged so far, so that a resumed run continues exactly from here."""
        from moma.training.state import save_state

        payload = {"state": state, "logger": self.logger.state(), "evals": self._n_evals, "time": time.time(),
                   "wall_s": time.time() - self._t0, "started": self._started}
        save_state(self.checkpoint_path, payload)
        self._checkpoint = payload

    def load_checkpoint(self) -> Any | None:
        """The state of the last ``save_checkpoint`` (of this or an earlier start), or None."""
        return None if self._checkpoint is None else self._checkpoint["state"]

    # -- evaluations and the final policy --------------------------------------------------

    def record_eval(self, step: int, returns: Sequence[float], **extra: float) -> dict[str, float]:
        """Record an evaluation point: the episode returns at ``step`` (environment steps,
        gradient steps or rounds, whichever the figure's x axis is). Logs ``eval/return``."""
        point = eval_point(step, returns, **extra)
        with open(self.run_dir / EVALS, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(point) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        self._n_evals += 1
        self.logger.log(step, {"eval/return": point["mean"], "eval/return_std": point["std"], **{f"eval/{k}": v for k, v in extra.items()}})
        return point

    def save_policy(self, obj: Any) -> Path:
        """Save the final policy atomically, in the form that loads back with one call.

        A ``MomaPolicy`` becomes ``policy.zip`` (``moma.policies.load_policy``), a Stable-Baselines3
        model its own ``policy.zip`` (``moma.experts.load_expert``); anything else (tensors and
        plain data) becomes ``policy.pt`` (``moma.training.state.load_state``)."""
        from moma.policies import MomaPolicy
        from moma.training.state import save_state

        if isinstance(obj, MomaPolicy):
            return obj.save(self.run_dir / POLICY_ZIP)
        if _is_sb3_model(obj):
            tmp = self.run_dir / f".{POLICY_ZIP}.tmp.zip"
            obj.save(tmp)
            os.replace(tmp, self.run_dir / POLICY_ZIP)
            return self.run_dir / POLICY_ZIP
        return save_state(self.policy_path, obj)


    # -- the end ---------------------------------------------------------------------------

    def finish(self, metrics: Mapping[str, float]) -> dict[str, Any]:
        """The run is done: close its metrics and write ``record.json`` (``moma.training.record``)
        from what the folder holds; ``close`` then drops the checkpoint. Returns the record."""
        from moma.logging import read_jsonl

        self.close_metrics()
        info = dict(self.run_info)
        config = self._config if self._config is not None else _started_config(self.run_dir / CONFIG, missing_ok=True)
        algorithm, env, seed = str(info.pop("algorithm", "?")), str(info.pop("env", "?")), int(info.pop("seed", 0))
        run_id = info.pop("run_id", None) or run_id_for(algorithm, env, seed, info.get("n_trajectories"),
                                                      {"config": config, "budget": info.get("budget")})
        record = make_record(run_id=run_id, algorithm=algorithm, env=env, seed=seed, config=config,
                             evals=read_jsonl(self.run_dir / EVALS), final=dict(metrics), wall_s=time.time() - self._t0,
                             started=self._started, resumed=self.resumed, **info)
        write_record(self.run_dir / RECORD, record)
        self.finished = True
        return record

    def close_metrics(self, stopping: bool = False) -> None:
        """Close the metrics files; a stopping run waits at most ``STOPPING_CLOSE_S`` for
        TensorBoard's writer (``moma.logging`` says why)."""
        if not self._closed:
            self._closed = True
            self.logger.close(timeout=STOPPING_CLOSE_S if stopping else None)

    def close(self, stopping: bool = False) -> None:
        """Close the metrics, drop the checkpoint once the run is finished (it is only for
        resuming, and may hold a replay buffer), and release the lock ``open`` took."""
        try:
            self.close_metrics(stopping)
            if self.finished:
                self.checkpoint_path.unlink(missing_ok=True)
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    def __enter__(self) -> "RunFolder":
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: Any) -> None:
        if kind is None:
            self.close()
            return
        # an error is on its way out: closing must not replace it
        try:
            self.close(stopping=not issubclass(kind, Exception))
        except Exception as close_err:  # pragma: no cover - a disk failing as the run fails
            self.log.warning("closing %s after %s: %s", self.run_dir, kind.__name__, close_err)


def remove_temporaries(run_dir: Path, names: Sequence[str]) -> list[Path]:
    """Remove the temporaries a killed atomic write of one of ``names`` left in ``run_dir``
    (``.NAME.*.tmp``, ``moma.io.atomic_open``; ``.NAME.tmp.zip``, an SB3 model's). Only its owner,
    lock held, may call it: no one else writes those files. Returns what was removed."""
    removed = []
    for name in names:
        for litter in (*run_dir.glob(f".{name}.*.tmp"), *run_dir.glob(f".{name}.tmp.zip")):
            with contextlib.suppress(FileNotFoundError):
                litter.unlink()
                removed.append(litter)
    return removed


def _started_config(path: Path, missing_ok: bool = False) -> dict[str, Any]:
    """The ``config`` of a run's config.json, or a ``DataError`` naming the file and what to do."""
    fix = "remove the run's folder (or overwrite it) to start the run over"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if missing_ok:
            return {}
        raise
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{path}: cannot read it ({err}); {fix}") from None
    try:
        data = json.loads(text)
    except ValueError as err:
        raise DataError(f"{path}: truncated or corrupt JSON ({err}); {fix}") from None
    if not isinstance(data, dict) or not isinstance(data.get("config", {}), dict):
        kind = type(data).__name__ if not isinstance(data, dict) else "object whose 'config' is not an object"
        raise DataError(f"{path}: holds a JSON {kind}, not a run's config (an object with 'config'); {fix}")
    return data.get("config", {})


def _is_sb3_model(obj: Any) -> bool:
    try:
        from stable_baselines3.common.base_class import BaseAlgorithm
    except ImportError:  # pragma: no cover
        return False
    return isinstance(obj, BaseAlgorithm)


def eval_point(step: int, returns: Sequence[float], **extra: float) -> dict[str, Any]:
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("an evaluation needs at least one return")
    n = int(values.size)
    std = float(values.std(ddof=1)) if n > 1 else 0.0
    return {"step": int(step), "mean": float(values.mean()), "std": std, "se": std / math.sqrt(n), "n": n,
            "returns": [float(v) for v in values], **{k: float(v) for k, v in extra.items()}}


def load_checkpoint_file(path: Path) -> dict[str, Any] | None:
    """A run's checkpoint payload (state, logger rows, eval count), or None when there is none.

    Loaded with ``weights_only=True``: a checkpoint never runs code. One written by a moma from
    before 2026-12 (pickled numpy states) is refused with what to do."""
    from moma.training.state import load_state

    path = Path(path)
    if not path.exists():
        return None
    try:
        payload = load_state(path)
    except DataError as err:
        raise DataError(f"{err}. If an older moma wrote it, remove {path} to start that run over") from None
    if not isinstance(payload, dict) or not {"state", "logger", "evals"} <= payload.keys():
        raise DataError(f"{path}: not a moma checkpoint (expected state, logger and evals)")
    return payload
