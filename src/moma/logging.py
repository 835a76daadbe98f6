"""One metrics stream per run: TensorBoard, CSV and JSON lines in the run's folder.

A learner's metrics go out through its points (``moma.training.learner``); the writer callbacks of
``moma.training.writers`` pass them to a ``MetricsLogger``, and ``moma.train`` writes a run
folder's metrics with the same writer. ``log(step, {"pi_loss": 0.3})`` writes ``train/pi_loss`` at
``step`` to

- ``metrics.jsonl``: one JSON object per call, ``{"step": 10, "time": 1.2, "train/pi_loss": 0.3}``;
- ``metrics.csv``: the same values in long form, one ``step,time,key,value`` row per value, so that
  a stream whose keys change over time (SB3 adds ``rollout/`` keys after the first episode) stays
  one appendable table;
- TensorBoard event files written straight into the run's folder, so that
  ``tensorboard --logdir STORE`` shows every run of a sweep under its run id.

Either part can be left out (``files=False``: TensorBoard only; ``tensorboard=False``: the two
tables only). Keys carry one of the fixed prefixes in ``PREFIXES``; a key without a prefix gets the
``prefix`` argument of ``log`` (``"train"`` unless told; ``full_keys``). An inner Stable-Baselines3 learner shares the same
stream through ``sb3_logger()`` (its ``rollout/`` and ``time/`` keys land beside ours).

Crash safety: each call appends whole lines and flushes them; ``flush()`` also fsyncs. A process
killed mid-line leaves at most one partial last line, which readers skip and which ``resume`` cuts
off. ``state()`` gives the row counts to keep with a checkpoint; a logger reopened with
``resume=state`` truncates the files to those rows (dropping what was logged after the
checkpoint, which the resumed run will log again) and tells TensorBoard to purge the later steps.
The ``time`` column (seconds since the run started) goes on from the checkpoint's time, so a
resumed run's rows keep increasing and the time spent stopped is not counted.

A run that is stopping (Ctrl-C, SIGTERM) closes its logger with ``close(timeout=STOPPING_CLOSE_S)``:
the interrupt may have been raised inside TensorBoard's writer queue, whose thread can then sleep
until its next flush (up to ``flush_secs``, 30 s) before it sees the close; the CSV and JSON lines
are closed at once, and a TensorBoard writer that does not close in time is left to die with the
process (its file then ends at its last flush, which is no earlier than the run's last checkpoint).
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

#: The prefixes a metric key may carry. ``rollout`` and ``time`` are Stable-Baselines3's own.
PREFIXES = ("train", "eval", "rollout", "time")

METRICS_JSONL = "metrics.jsonl"
METRICS_CSV = "metrics.csv"
_CSV_HEADER = "step,time,key,value\n"
#: Seconds a stopping run waits for TensorBoard's writer to close (``MetricsLogger.close``).
STOPPING_CLOSE_S = 1.0

_log = logging.getLogger(__name__)


class MetricsLogger:
    """Metrics of one run, written under ``run_dir``.

    ``resume``: a ``state()`` saved with a checkpoint; the files are cut back to it. Without it the
    logger starts fresh when ``fresh`` is true (the runner's choice for a run with no checkpoint)
    and otherwise appends to what is there. ``files`` / ``tensorboard``: write the JSON lines and
    CSV tables / TensorBoard's event files (a fresh start removes only what it writes).
    """

    def __init__(
        self,
        run_dir: str | os.PathLike,
        *,
        resume: Mapping[str, int] | None = None,
        fresh: bool = False,
        tensorboard: bool = True,
        files: bool = True,
    ):
        if not files and not tensorboard:
            raise ValueError("a MetricsLogger writes the tables (files=True), TensorBoard (tensorboard=True) or both")
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        jsonl, csv = self.run_dir / METRICS_JSONL, self.run_dir / METRICS_CSV
        elapsed = 0.0  # the time column goes on from here: a resumed run's clock does not restart
        if resume is not None:
            self._jsonl_rows = truncate_lines(jsonl, int(resume["jsonl_rows"]))
            self._csv_rows = max(truncate_lines(csv, int(resume["csv_rows"]) + 1) - 1, 0)
            self.last_step = int(resume["last_step"])
            # Checkpoints written before the state kept the time: the last row's.
            elapsed = float(resume["time"]) if "time" in resume else _last_time(jsonl)
        elif fresh:
            if files:
                for path in (jsonl, csv):
                    path.unlink(missing_ok=True)
            if tensorboard:
                for old in self.run_dir.glob("events.out.tfevents.*"):
                    old.unlink()
            self._jsonl_rows, self._csv_rows, self.last_step = 0, 0, -1
        elif files:  # append: only drop a partial last line
            self._jsonl_rows = truncate_lines(jsonl, None)
            self._csv_rows = max(truncate_lines(csv, None) - 1, 0)
            self.last_step = _last_step(jsonl)
            elapsed = _last_time(jsonl)
        else:  # TensorBoard alone appends a new event file
            self._jsonl_rows, self._csv_rows, self.last_step = 0, 0, -1
        self._t0 = time.time() - elapsed
        self._jsonl = self._csv = None
        if files:
            self._jsonl = open(jsonl, "a", encoding="utf-8")
            new_csv = not csv.exists() or csv.stat().st_size == 0
            self._csv = open(csv, "a", encoding="utf-8")
            if new_csv:
                self._csv.write(_CSV_HEADER)
                self._csv.flush()
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step: TensorBoard drops events at or after it from the earlier files, so a
            # resumed run does not show the steps logged after its checkpoint twice.
            purge = self.last_step + 1 if resume is not None else None
            self._tb = SummaryWriter(log_dir=str(self.run_dir), purge_step=purge, flush_secs=30)

    def log(self, step: int, metrics: Mapping[str, float], prefix: str = "train") -> None:
        """Record ``metrics`` at ``step``. Bare keys get ``prefix/``; values must be numbers."""
        step = int(step)
        row: dict[str, Any] = {"step": step, "time": round(time.time() - self._t0, 3), **full_keys(metrics, prefix)}
        if len(row) == 2:
            return
        if self._jsonl is not None:
            # JSON has no NaN/inf: write them as null in JSON lines, as text in the CSV.
            self._jsonl.write(
                json.dumps({k: (v if _finite(v) else None) for k, v in row.items()}) + "\n"
            )
            self._jsonl.flush()
            lines = [f"{step},{row['time']},{k},{v!r}\n" for k, v in row.items() if "/" in k]
            self._csv.write("".join(lines))
            self._csv.flush()
            self._jsonl_rows += 1
            self._csv_rows += len(lines)
        self.last_step = max(self.last_step, step)
        if self._tb is not None:
            for key, value in row.items():
                if "/" in key:
                    self._tb.add_scalar(key, value, global_step=step)

    def state(self) -> dict[str, float]:
        """Row counts and the time column's clock, to save with a checkpoint (flushes first, so
        the rows are on disk)."""
        self.flush()
        return {
            "jsonl_rows": self._jsonl_rows,
            "csv_rows": self._csv_rows,
            "last_step": self.last_step,
            "time": round(time.time() - self._t0, 3),
        }

    def flush(self) -> None:
        self._flush_files()
        if self._tb is not None:
            self._tb.flush()

    def _flush_files(self) -> None:
        for handle in (self._jsonl, self._csv):
            if handle is not None and not handle.closed:
                handle.flush()
                os.fsync(handle.fileno())

    def close(self, timeout: float | None = None) -> None:
        """Flush and close the files. ``timeout``: seconds to wait for TensorBoard's writer to
        close (None: as long as it takes); one still busy then is left behind with a warning."""
        self._flush_files()
        for handle in (self._jsonl, self._csv):
            if handle is not None:
                handle.close()
        tb, self._tb = self._tb, None
        if tb is None:
            return
        if timeout is None:
            tb.close()
            return
        # In a thread of its own (a daemon: it dies with the process), since its flush can wait
        # on a queue that an interrupt left without a wake-up.
        closer = threading.Thread(target=tb.close, name="moma-close-tensorboard", daemon=True)
        closer.start()
        closer.join(timeout)
        if closer.is_alive():
            _log.warning("TensorBoard's writer in %s did not close within %.1f s; left behind (metrics.jsonl "
                         "and metrics.csv hold every row)", self.run_dir, timeout)

    def __enter__(self) -> "MetricsLogger":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def sb3_logger(self):
        """A Stable-Baselines3 ``Logger`` whose records land in this same stream.

        Use it with ``model.set_logger(ctx.logger.sb3_logger())``. SB3's dump step is its
        ``num_timesteps``; non-numeric values (strings, videos) are left out.
        """
        from stable_baselines3.common.logger import KVWriter, Logger

        outer = self

        class _Forward(KVWriter):
            def write(self, key_values, key_excluded, step=0):
                numbers = {}
                for key, value in key_values.items():
                    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                        continue
                    # SB3's keys come prefixed ("rollout/ep_rew_mean", "time/fps"); anything
                    # else is filed under train/.
                    head = key.split("/", 1)[0] if "/" in key else None
                    numbers[key if head in PREFIXES else f"train/{key.replace('/', '_')}"] = value
                outer.log(step, numbers)

            def close(self):
                outer.flush()

        return Logger(folder=str(self.run_dir), output_formats=[_Forward()])


def full_keys(metrics: Mapping[str, float], prefix: str = "train") -> dict[str, float]:
    """``metrics`` with every key under one of ``PREFIXES`` (a bare key gets ``prefix/``), as floats."""
    if prefix not in PREFIXES:
        raise ValueError(f"prefix {prefix!r} is not one of {PREFIXES}")
    out = {}
    for key, value in metrics.items():
        full = key if "/" in key else f"{prefix}/{key}"
        head = full.split("/", 1)[0]
        if head not in PREFIXES:
            raise ValueError(f"metric {key!r}: prefix {head!r} is not one of {PREFIXES}")
        out[full] = float(value)
    return out


def read_metrics(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """The JSON-lines rows of a run, skipping a partial or corrupt line (a run still writing)."""
    return read_jsonl(Path(run_dir) / METRICS_JSONL)


def read_jsonl(path: str | os.PathLike) -> list[dict[str, Any]]:
    rows = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return rows
    for line in text.splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def truncate_lines(path: Path, keep: int | None) -> int:
    """Keep the first ``keep`` complete lines of ``path`` (all when None); return how many remain."""
    if not path.exists():
        return 0
    data = path.read_bytes()
    lines = data.split(b"\n")[:-1]  # what follows the last newline is a partial line
    if keep is not None:
        lines = lines[:keep]
    new = b"".join(line + b"\n" for line in lines)
    if new != data:
        with open(path, "r+b") as handle:
            handle.truncate(len(new))
            handle.flush()
            os.fsync(handle.fileno())
    return len(lines)


def _last_step(path: Path) -> int:
    rows = read_jsonl(path)
    return max((int(r["step"]) for r in rows if "step" in r), default=-1)


def _last_time(path: Path) -> float:
    rows = read_jsonl(path)
    return max((float(r["time"]) for r in rows if isinstance(r.get("time"), (int, float))), default=0.0)


def _finite(value: Any) -> bool:
    return not isinstance(value, float) or math.isfinite(value)
