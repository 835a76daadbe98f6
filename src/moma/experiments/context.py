"""What a trainer gets besides its spec: the run's folder, checkpoints, metrics and evaluations."""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence, TypeVar

import numpy as np

from moma.errors import ConfigError
from moma.experiments import store as S
from moma.experiments.spec import RunSpec
from moma.io import as_json, atomic_write_bytes, atomic_write_json
from moma.logging import MetricsLogger

C = TypeVar("C")


class RunContext:
    """Handed to ``train_run(spec, ctx)``; see ``moma.experiments`` for the contract.

    run_dir: the run's folder (anything else the trainer writes goes here).
    checkpoint_path, policy_path: where ``save_checkpoint`` and ``save_policy`` write.
    logger: the run's ``MetricsLogger`` (``ctx.logger.sb3_logger()`` for an inner SB3 learner).
    log: a ``logging.Logger`` writing to the run's log.txt.
    resumed: True when a checkpoint from an earlier start exists (``load_checkpoint()`` has it).
    num_threads: the torch threads this run may use (already set by the runner).
    """

    def __init__(
        self,
        spec: RunSpec,
        run_dir: Path,
        logger: MetricsLogger,
        log: logging.Logger,
        checkpoint: dict[str, Any] | None,
        num_threads: int | None = None,
    ):
        self.spec = spec
        self.run_dir = Path(run_dir)
        self.checkpoint_path = self.run_dir / S.CHECKPOINT
        self.policy_path = self.run_dir / S.POLICY
        self.logger = logger
        self.log = log
        self.num_threads = num_threads
        self._checkpoint = checkpoint
        self._n_evals = int(checkpoint["evals"]) if checkpoint else 0
        self.resumed = checkpoint is not None

    # -- configuration ---------------------------------------------------------------------

    def config(self, defaults: C) -> C:
        """The spec's overrides applied to ``defaults`` (a dataclass instance or a dict).

        Unknown fields are a ``ConfigError``. The resolved config is written to config.json.
        """
        overrides = dict(self.spec.overrides)
        if dataclasses.is_dataclass(defaults) and not isinstance(defaults, type):
            names = {f.name for f in dataclasses.fields(defaults)}
            unknown = sorted(set(overrides) - names)
            if unknown:
                raise ConfigError(
                    f"{type(defaults).__name__} has no field {', '.join(unknown)} "
                    f"(overrides of run {self.spec.run_id})"
                )
            resolved = dataclasses.replace(defaults, **overrides)
            self.write_config(dataclasses.asdict(resolved))
            return resolved
        if isinstance(defaults, Mapping):
            unknown = sorted(set(overrides) - set(defaults))
            if unknown:
                raise ConfigError(f"unknown config keys {unknown} (overrides of run {self.spec.run_id})")
            resolved = {**defaults, **overrides}
            self.write_config(resolved)
            return resolved  # type: ignore[return-value]
        raise TypeError("config() takes a dataclass instance or a dict of defaults")

    def write_config(self, config: Mapping[str, Any]) -> None:
        """Record the trainer's resolved config (called by ``config``; call it yourself otherwise).

        On a resume it is checked against the config the run started with: a field whose value
        differs (a default changed since, as the run id names only the overrides) is a
        ``ConfigError``, since the resumed run would mix two configs; a field that is new since
        the run started takes its default, with a warning in the run's log.
        """
        path = self.run_dir / S.CONFIG
        if self.resumed and path.exists():
            started = json.loads(path.read_text()).get("config", {})
            now = as_json(dict(config))
            changed = {k: (started[k], now[k]) for k in started.keys() & now.keys() if started[k] != now[k]}
            if changed:
                detail = "; ".join(f"{k}: {old!r} then, {new!r} now" for k, (old, new) in sorted(changed.items()))
                raise ConfigError(
                    f"{path}: run {self.spec.run_id} was started with another config ({detail}); a default has "
                    "changed since, and resuming would mix the two. Give another store (--out) or remove the run's folder."
                )
            added = sorted(now.keys() - started.keys())
            if added:
                self.log.warning("config fields new since this run started, taking their defaults: %s",
                                 ", ".join(f"{k}={now[k]!r}" for k in added))
        atomic_write_json(path, {"spec": self.spec.to_dict(), "config": dict(config)})

    # -- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, state: Any) -> None:
        """Save ``state`` (anything ``torch.save`` takes) atomically, with the metrics and
        evaluations logged so far, so that a resumed run continues exactly from here."""
        import torch

        payload = {"state": state, "logger": self.logger.state(), "evals": self._n_evals, "time": time.time()}
        buffer = io.BytesIO()
        torch.save(payload, buffer)
        atomic_write_bytes(self.checkpoint_path, buffer.getvalue())
        self._checkpoint = payload

    def load_checkpoint(self) -> Any | None:
        """The state of the last ``save_checkpoint`` (of this or an earlier start), or None."""
        return None if self._checkpoint is None else self._checkpoint["state"]

    # -- evaluations and the final policy --------------------------------------------------

    def record_eval(self, step: int, returns: Sequence[float], **extra: float) -> dict[str, float]:
        """Record an evaluation point: the episode returns at ``step`` (environment steps,
        gradient steps or rounds, whichever the figure's x axis is). Logs ``eval/return``."""
        values = np.asarray(returns, dtype=np.float64).reshape(-1)
        if values.size == 0:
            raise ValueError("record_eval needs at least one return")
        n = int(values.size)
        std = float(values.std(ddof=1)) if n > 1 else 0.0
        point = {
            "step": int(step),
            "mean": float(values.mean()),
            "std": std,
            "se": std / math.sqrt(n),
            "n": n,
            "returns": [float(v) for v in values],
            **{k: float(v) for k, v in extra.items()},
        }
        with open(self.run_dir / S.EVALS, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(point) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        self._n_evals += 1
        self.logger.log(step, {"eval/return": point["mean"], "eval/return_std": std, **{f"eval/{k}": v for k, v in extra.items()}})
        return point

    def save_policy(self, obj: Any) -> Path:
        """Save the final policy atomically, in the form that loads back with one call.

        A ``MomaPolicy`` becomes ``policy.zip`` (``moma.policies.load_policy``), a Stable-Baselines3
        model its own ``policy.zip`` (``moma.experts.load_expert``); anything else that
        ``torch.save`` takes becomes ``policy.pt``."""
        import torch

        from moma.policies import MomaPolicy

        if isinstance(obj, MomaPolicy):
            return obj.save(self.run_dir / S.POLICY_ZIP)
        if _is_sb3_model(obj):
            tmp = self.run_dir / f".{S.POLICY_ZIP}.tmp.zip"
            obj.save(tmp)
            os.replace(tmp, self.run_dir / S.POLICY_ZIP)
            return self.run_dir / S.POLICY_ZIP
        buffer = io.BytesIO()
        torch.save(obj, buffer)
        atomic_write_bytes(self.policy_path, buffer.getvalue())
        return self.policy_path


def _is_sb3_model(obj: Any) -> bool:
    try:
        from stable_baselines3.common.base_class import BaseAlgorithm
    except ImportError:  # pragma: no cover
        return False
    return isinstance(obj, BaseAlgorithm)


def load_checkpoint_file(path: Path) -> dict[str, Any] | None:
    """The runner's view of a checkpoint: the whole payload (state, logger rows, eval count)."""
    if not path.exists():
        return None
    import torch

    # weights_only=False: the file is this run's own checkpoint (numpy RNG states, dataclasses).
    return torch.load(path, map_location="cpu", weights_only=False)
