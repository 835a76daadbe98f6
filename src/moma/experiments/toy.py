"""A stand-in trainer: a deterministic noisy learning curve, so sweeps are testable today.

It behaves like a real trainer in every way the runner cares about: it reads its config from the
spec's overrides, trains a small torch model (a linear regression by SGD, whose loss it logs as
``train/loss``), evaluates every ``eval_every`` steps (episode "returns" that approach the
expert's with the step and the number of trajectories, plus seeded noise), checkpoints its whole
state (weights and both random generators), and saves a final policy. A run resumed from a
checkpoint gives exactly the numbers of an uninterrupted one. Flags make it fail, sleep or kill
its own process, for the tests.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import torch

from moma.experiments.context import RunContext
from moma.experiments.spec import RunSpec

STARTS_FILE = "toy_starts.txt"


@dataclasses.dataclass(frozen=True)
class ToyConfig:
    steps: int = 200
    """Training steps."""
    eval_every: int = 50
    """Evaluate (and record an eval point) every this many steps, and at the end."""
    checkpoint_every: int = 50
    """Checkpoint every this many steps."""
    episodes: int = 5
    """Episodes per evaluation."""
    rate: float = 1.0
    """How fast the curve approaches its plateau (larger: faster)."""
    expert_return: float = 100.0
    """The plateau with unlimited data."""
    noise: float = 5.0
    """Standard deviation of an episode's return around the curve."""
    lr: float = 0.05
    """SGD step size of the regression."""
    fail_at_step: int | None = None
    """Raise a RuntimeError on reaching this step (a trainer bug)."""
    fail_once_at_step: int | None = None
    """Raise on reaching this step on the run's first start only (a transient failure: the next
    sweep resumes it from its checkpoint)."""
    sleep_per_step: float = 0.0
    """Seconds to sleep each step (to make runs slow enough to interrupt)."""
    die_at_step: int | None = None
    """SIGKILL this process on reaching this step (a worker dying mid-run)."""


def curve(step: int, n_trajectories: int | None, cfg: ToyConfig) -> float:
    """The noiseless return at ``step``: more data raises the plateau, more steps approach it."""
    n = n_trajectories or 25
    plateau = cfg.expert_return * (1.0 - 0.5 / math.sqrt(n))
    return plateau * (1.0 - math.exp(-5.0 * cfg.rate * step / cfg.steps))


def train_run(spec: RunSpec, ctx: RunContext) -> dict[str, float]:
    cfg = ctx.config(ToyConfig())
    with open(ctx.run_dir / STARTS_FILE, "a") as handle:  # an independent count of starts, for tests
        handle.write(f"{os.getpid()}\n")
    first_start = count_starts(ctx.run_dir) == 1

    state = ctx.load_checkpoint()
    if state is None:
        gen = torch.Generator().manual_seed(spec.seed)
        w_true = torch.randn(4, generator=gen)
        state = {
            "step": 0,
            "w": torch.zeros(4),
            "w_true": w_true,
            "torch_rng": gen.get_state(),
            "np_rng": np.random.default_rng(spec.seed).bit_generator.state,
        }
    gen = torch.Generator()
    gen.set_state(state["torch_rng"])
    rng = np.random.default_rng()
    rng.bit_generator.state = state["np_rng"]
    w, w_true = state["w"].clone(), state["w_true"]

    step = state["step"]
    loss, point = float("nan"), {"mean": float("nan")}
    while step < cfg.steps:
        x = torch.randn(16, 4, generator=gen)
        err = x @ w - x @ w_true
        loss = float((err**2).mean())
        w -= cfg.lr * 2.0 * (x.T @ err) / len(err)
        step += 1
        if cfg.sleep_per_step:
            time.sleep(cfg.sleep_per_step)
        if cfg.die_at_step is not None and step == cfg.die_at_step:
            os.kill(os.getpid(), signal.SIGKILL)
        if cfg.fail_at_step is not None and step == cfg.fail_at_step:
            raise RuntimeError(f"toy trainer told to fail at step {step}")
        if first_start and cfg.fail_once_at_step is not None and step == cfg.fail_once_at_step:
            raise RuntimeError(f"toy trainer told to fail once at step {step}")
        if step % 10 == 0:
            ctx.logger.log(step, {"loss": loss})
        if step % cfg.eval_every == 0 or step == cfg.steps:
            mean = curve(step, spec.n_trajectories, cfg)
            point = ctx.record_eval(step, mean + cfg.noise * rng.standard_normal(cfg.episodes))
        if step % cfg.checkpoint_every == 0 and step < cfg.steps:
            ctx.save_checkpoint(
                {"step": step, "w": w.clone(), "w_true": w_true, "torch_rng": gen.get_state(), "np_rng": rng.bit_generator.state}
            )

    ctx.save_policy({"w": w})
    return {
        "eval/return": point["mean"],
        "train/loss": loss,
        "weight_error": float((w - w_true).norm()),
    }


def count_starts(run_dir) -> int:
    """How often ``train_run`` was entered for the run in ``run_dir``."""
    try:
        return len((Path(run_dir) / STARTS_FILE).read_text().splitlines())
    except FileNotFoundError:
        return 0
