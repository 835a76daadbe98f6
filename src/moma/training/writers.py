"""Callbacks that write a learner's metrics: give them to ``learn`` or to ``moma.train``.

A learner's metrics go out only through its points (``moma.training.learner``), so a writer is
a ``Callback`` that subscribes to them, the same for a plain ``learn`` and for ``moma.train``
(which writes its run folder's ``metrics.jsonl`` through a ``MetricsWriter`` too)::

    learner.learn(5_000, callbacks=[moma.JSONLinesWriter("runs/bc"), moma.TensorBoardWriter("runs/bc")])

- ``MetricsWriter(folder)``: ``metrics.jsonl``, ``metrics.csv`` and TensorBoard's event files,
  exactly as a run folder has them (``moma.logging.MetricsLogger``: whole lines, flushed, a torn
  last line dropped on reopening);
- ``JSONLinesWriter(folder)``: the JSON lines and CSV tables alone;
  ``TensorBoardWriter(folder)``: the event files alone (``tensorboard --logdir folder``);
- ``WandbWriter(project=...)``: Weights & Biases (``pip install "moma-il[wandb]"``), ``wandb.log``
  at every point.

A bare metric key is written under ``train/`` (``moma.logging.full_keys``). A writer given a
folder opens it at the first ``learn`` it sees, emptying what it writes there (``append=True``:
keeping it), appends at later calls, and closes its files at the end of each call. Given a
``MetricsLogger`` it writes to it and leaves opening and closing to its owner (a run folder).
"""

from __future__ import annotations

import os
import sys
from typing import Any

from moma.logging import STOPPING_CLOSE_S, MetricsLogger, full_keys
from moma.training.learner import Callback


class MetricsWriter(Callback):
    """Writes every point's metrics at its step to ``target``: a folder (or a ``MetricsLogger``,
    not closed here). ``files``: the JSON lines and CSV tables; ``tensorboard``: event files."""

    def __init__(self, target: str | os.PathLike | MetricsLogger, *, files: bool = True, tensorboard: bool = True,
                 append: bool = False):
        if not files and not tensorboard:
            raise ValueError("a MetricsWriter writes the tables (files=True), TensorBoard (tensorboard=True) or both")
        self.owned = not isinstance(target, MetricsLogger)
        self.logger: MetricsLogger | None = None if self.owned else target
        self.run_dir = target.run_dir if not self.owned else target
        self.files, self.tensorboard, self.append = files, tensorboard, append
        self._opened = False

    def on_start(self, learner: Any) -> None:
        if self.owned and self.logger is None:
            # the first call starts the folder over unless told to append; later calls append
            fresh = not (self.append or self._opened)
            self.logger = MetricsLogger(self.run_dir, fresh=fresh, files=self.files, tensorboard=self.tensorboard)
            self._opened = True

    def on_point(self, learner: Any, step: int, metrics: dict[str, float]) -> None:
        if self.logger is None:
            raise RuntimeError("MetricsWriter: a point before on_start (give the writer to learn() or moma.train)")
        if metrics:
            self.logger.log(step, metrics)

    def on_end(self, learner: Any) -> None:
        if self.owned and self.logger is not None:
            self.close()

    def close(self) -> None:
        """Close the files (a writer that owns them; ``on_end`` does it after every call)."""
        logger, self.logger = self.logger, None
        if logger is not None and self.owned:
            # a stopping call (Ctrl-C) does not wait long on TensorBoard's writer thread
            stopping = isinstance(sys.exc_info()[1], (KeyboardInterrupt, SystemExit))
            logger.close(timeout=STOPPING_CLOSE_S if stopping else None)


class JSONLinesWriter(MetricsWriter):
    """``metrics.jsonl`` (one object per point) and ``metrics.csv`` (one row per value) in ``folder``."""

    def __init__(self, folder: str | os.PathLike, *, append: bool = False):
        super().__init__(folder, files=True, tensorboard=False, append=append)


class TensorBoardWriter(MetricsWriter):
    """TensorBoard event files in ``folder``, one scalar per metric at each point's step."""

    def __init__(self, folder: str | os.PathLike, *, append: bool = False):
        super().__init__(folder, files=False, tensorboard=True, append=append)


class WandbWriter(Callback):
    """``wandb.log(metrics, step=step)`` at every point, keys as in ``metrics.jsonl``.

    ``run``: a run from ``wandb.init``; without it the first ``learn`` calls
    ``wandb.init(**init_kwargs)`` (``project=``, ``config=``, ``mode="offline"``, ...) and ``finish()``
    ends that run. Needs the optional extra: ``pip install "moma-il[wandb]"``.
    """

    def __init__(self, run: Any = None, **init_kwargs: Any):
        try:
            import wandb  # noqa: F401
        except ImportError:
            from moma.errors import ConfigError

            raise ConfigError('WandbWriter needs Weights & Biases: pip install "moma-il[wandb]" (or pip install wandb)') from None
        self.run, self.init_kwargs, self.owned = run, init_kwargs, run is None

    def on_start(self, learner: Any) -> None:
        if self.run is None:
            import wandb

            kwargs = dict(self.init_kwargs)
            from moma.training.learner import config_to_json

            about = {"learner": learner.name, "env_id": learner.env_id, "seed": learner.seed}
            kwargs.setdefault("config", {**about, **config_to_json(learner.config)})
            self.run = wandb.init(**kwargs)

    def on_point(self, learner: Any, step: int, metrics: dict[str, float]) -> None:
        if metrics:
            self.run.log(full_keys(metrics), step=int(step), commit=True)

    def finish(self) -> None:
        """End the run this writer started (one given as ``run`` is its owner's to finish)."""
        if self.owned and self.run is not None:
            self.run.finish()
            self.run = None
