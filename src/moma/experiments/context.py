"""What a trainer gets besides its spec: the run's folder (``moma.training.RunFolder``) and its spec.

The runner opens it with ``RunContext.open(run_dir, spec=..., lock=...)`` (``RunFolder.open``),
under the lock it took before reading the run's status."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any, Mapping, TypeVar

from moma.errors import ConfigError
from moma.experiments.spec import RunSpec
from moma.experiments.store import FINAL
from moma.logging import MetricsLogger
from moma.training.run import RunFolder, load_checkpoint_file  # noqa: F401  (re-exported for the runner)

C = TypeVar("C")


class RunContext(RunFolder):
    """Handed to ``train_run(spec, ctx)``; see ``moma.experiments`` for the contract.

    Everything of ``RunFolder`` (run_dir, logger, log, checkpoints, ``record_eval``,
    ``save_policy``), plus the spec and the torch threads this run may use (already set).
    """

    atomic_files = (*RunFolder.atomic_files, FINAL)

    def __init__(
        self,
        spec: RunSpec,
        run_dir: Path,
        logger: MetricsLogger,
        log: logging.Logger,
        checkpoint: dict[str, Any] | None,
        num_threads: int | None = None,
    ):
        super().__init__(run_dir, logger, log, checkpoint)
        self.spec = spec
        self.num_threads = num_threads
        self.describe_run(run_id=spec.run_id, algorithm=spec.algorithm, env=spec.env, seed=spec.seed,
                          n_trajectories=spec.n_trajectories, data=spec.data, spec=spec.to_dict())

    def config(self, defaults: C) -> C:
        """The spec's overrides applied to ``defaults`` (a dataclass instance, type-checked by
        ``moma.config.replace_checked``, or a dict). Unknown fields are a ``ConfigError``. The
        resolved config is written to config.json."""
        from moma.config import replace_checked

        overrides = dict(self.spec.overrides)
        if dataclasses.is_dataclass(defaults) and not isinstance(defaults, type):
            resolved = replace_checked(defaults, overrides, where=f"overrides of run {self.spec.run_id}")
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

    def write_config(self, config: Mapping[str, Any], about: Mapping[str, Any] | None = None, name: str | None = None) -> None:
        from moma.threads import thread_settings

        about = {"spec": self.spec.to_dict(), "threads": thread_settings(), **dict(about or {})}
        super().write_config(config, about=about, name=name or self.spec.run_id)
