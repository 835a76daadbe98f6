"""A run's folder: metrics, evaluations, checkpoints and the final policy, written safely.

``RunFolder`` is what ``moma.training.train`` writes through, for a run started from Python, from
``moma train`` or by the experiment runner (whose ``RunContext`` adds the run's spec):

- ``metrics.csv`` / ``metrics.jsonl`` / TensorBoard events (``logger``, ``moma.logging``);
- ``evals.jsonl``: one line per evaluation (``record_eval``), fsynced;
- ``checkpoint.pt``: everything needed to continue, written atomically and loaded with
  ``weights_only=True`` (``moma.training.state``), with the metric and evaluation counts so that a
  resumed run drops what was logged after it and logs it again exactly once;
- ``config.json`` and ``policy.zip``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from moma.errors import ConfigError
from moma.io import as_json, atomic_write_json
from moma.logging import MetricsLogger, truncate_lines

CHECKPOINT = "checkpoint.pt"
EVALS = "evals.jsonl"
CONFIG = "config.json"
POLICY_ZIP = "policy.zip"
POLICY = "policy.pt"


class RunFolder:
    """One run's folder. ``checkpoint``: the payload loaded from an earlier start (or None).

    run_dir: the folder; logger: its ``MetricsLogger``; log: a ``logging.Logger`` (log.txt when
    the runner made it); resumed: True when ``checkpoint`` is given.
    """

    def __init__(self, run_dir: str | os.PathLike, logger: MetricsLogger, log: logging.Logger, checkpoint: dict[str, Any] | None):
        self.run_dir = Path(run_dir)
        self.checkpoint_path = self.run_dir / CHECKPOINT
        self.policy_path = self.run_dir / POLICY
        self.logger = logger
        self.log = log
        self._checkpoint = checkpoint
        self._n_evals = int(checkpoint["evals"]) if checkpoint else 0
        self.resumed = checkpoint is not None

    @classmethod
    def open(cls, run_dir: str | os.PathLike, resume: bool = True, log: logging.Logger | None = None) -> "RunFolder":
        """The folder ready to write: resumed from its checkpoint when there is one (and ``resume``),
        else fresh (its metrics and evaluations emptied)."""
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        checkpoint = load_checkpoint_file(run_dir / CHECKPOINT) if resume else None
        if checkpoint is not None:
            logger = MetricsLogger(run_dir, resume=checkpoint["logger"])
            truncate_lines(run_dir / EVALS, int(checkpoint["evals"]))
        else:
            logger = MetricsLogger(run_dir, fresh=True)
            (run_dir / EVALS).unlink(missing_ok=True)
        return cls(run_dir, logger, log or logging.getLogger("moma.train"), checkpoint)

    # -- configuration ---------------------------------------------------------------------

    def write_config(self, config: Mapping[str, Any], about: Mapping[str, Any] | None = None, name: str = "run") -> None:
        """Record the run's resolved config. On a resume it is checked against the config the run
        started with: a field whose value differs (a default changed since) is a ``ConfigError``,
        since the resumed run would mix two configs; a field that is new since the run started
        takes its default, with a warning in the run's log."""
        path = self.run_dir / CONFIG
        if self.resumed and path.exists():
            started = json.loads(path.read_text()).get("config", {})
            now = as_json(dict(config))
            changed = {k: (started[k], now[k]) for k in started.keys() & now.keys() if started[k] != now[k]}
            if changed:
                detail = "; ".join(f"{k}: {old!r} then, {new!r} now" for k, (old, new) in sorted(changed.items()))
                raise ConfigError(
                    f"{path}: run {name} was started with another config ({detail}); a default has "
                    "changed since, and resuming would mix the two. Give another store (--out) or remove the run's folder."
                )
            added = sorted(now.keys() - started.keys())
            if added:
                self.log.warning("config fields new since this run started, taking their defaults: %s",
                                 ", ".join(f"{k}={now[k]!r}" for k in added))
        atomic_write_json(path, {**dict(about or {}), "config": dict(config)})

    # -- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, state: Any) -> None:
        """Save ``state`` (tensors, numpy arrays, plain data) atomically, with the metrics and
        evaluations logged so far, so that a resumed run continues exactly from here."""
        from moma.training.state import save_state

        payload = {"state": state, "logger": self.logger.state(), "evals": self._n_evals, "time": time.time()}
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
    from moma.errors import DataError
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
