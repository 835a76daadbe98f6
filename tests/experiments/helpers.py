"""Shared helpers for the experiments tests: tiny toy sweeps that run in well under a second."""

from __future__ import annotations

import json
import time
from pathlib import Path

from moma.experiments import RunSpec, Store


def toy_spec(seed: int = 0, n: int = 4, **overrides) -> RunSpec:
    """A toy run of 60 steps, evaluated and checkpointed every 20."""
    cfg = {"steps": 60, "eval_every": 20, "checkpoint_every": 20, **overrides}
    return RunSpec("toy", "toy-env", seed=seed, n_trajectories=n, overrides=cfg)


def results(store_dir) -> dict[str, tuple]:
    """run id -> (final metrics, evaluation points) of every complete run."""
    out = {}
    for rec in Store(store_dir).records():
        if rec.state == "complete":
            out[rec.run_id] = (rec.final, [(p["step"], p["returns"]) for p in rec.evals])
    return out


def status(store_dir, run_id) -> dict:
    return json.loads((Path(store_dir) / "runs" / run_id / "status.json").read_text())


def stall_tensorboard(logger) -> None:
    """What an interrupt raised inside TensorBoard's writer queue can do (seen in a pool worker
    stopped by SIGTERM): the writer thread sleeps in its queue until its next flush, 30 s away,
    and a close that it would have seen at once waits for it. Call after a first ``log``."""
    time.sleep(0.2)  # the writer thread has written and flushed the first rows, and sleeps
    queue = logger._tb.file_writer.event_writer._async_writer._byte_queue
    queue.not_empty.notify = lambda n=1: None
