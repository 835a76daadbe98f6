"""The one training driver: evaluation, checkpoints, metrics, progress and resume, for every learner.

``train(learner, steps, run_dir)`` runs ``learner.learn`` with a callback that, at the learner's
points (``moma.training.learner``),

- writes the learner's metrics under ``train/`` with a ``moma.training.writers.MetricsWriter`` on
  the run folder's ``MetricsLogger`` (CSV, JSON lines, TensorBoard), the callback a plain
  ``learn`` can be given too: the driver only subscribes to the learner's points;
- evaluates the policy every ``eval_every`` steps on ``eval_episodes`` seeded episodes (episode k
  of a run of seed s is seeded ``eval_seed + s + k`` in every family) and records ``eval/return``;
- checkpoints every ``checkpoint_every`` steps, atomically, loadable without unpickling;

then evaluates once more at the end (unless the last point was evaluated), and saves
``policy.zip``. Started again on the same folder, it resumes from the last checkpoint and gives
the numbers of an uninterrupted run. An interrupt (Ctrl-C, or SIGTERM through ``moma``'s CLI)
leaves the last checkpoint in place.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from moma.errors import ConfigError
from moma.training.learner import Callback, Learner
from moma.training.run import RunFolder
from moma.training.writers import MetricsWriter


@dataclasses.dataclass(frozen=True)
class Schedule:
    """When a learner is evaluated and checkpointed, in its own steps.

    total: the run's length; eval_every / checkpoint_every: 0 for never (but at the end);
    at_start: points from step 0 count (online learners evaluate before they train);
    nominal: evaluations are recorded at the scheduled step (a multiple of ``eval_every``, shared
    by every seed) rather than where the learner was (an SB3 rollout may end past it).
    """

    total: int
    eval_every: int
    eval_episodes: int
    eval_seed: int = 1_000_000
    checkpoint_every: int = 0
    at_start: bool = False
    nominal: bool = False

    def __post_init__(self):
        for name in ("total", "eval_every", "checkpoint_every", "eval_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{name} must be a non-negative integer, got {value!r}")
        if isinstance(self.eval_episodes, bool) or not isinstance(self.eval_episodes, int) or self.eval_episodes < 1:
            raise ConfigError(f"eval_episodes must be at least 1, got {self.eval_episodes!r}")


@dataclasses.dataclass
class TrainResult:
    """What ``train`` returns: the evaluations (``eval_point`` dicts), the final metrics, the run's folder."""

    learner: Learner
    evals: list[dict]
    metrics: dict[str, float]
    run_dir: Path | None


class _Driver(Callback):
    """The callback behind ``train``: evaluation and checkpoints on the schedule, metrics at every point."""

    def __init__(self, schedule: Schedule, folder: RunFolder | None, verbose: bool = True):
        self.s, self.folder, self.verbose = schedule, folder, verbose
        self.next_eval = 0 if schedule.at_start else schedule.eval_every
        self.next_checkpoint = 0 if schedule.at_start else schedule.checkpoint_every
        self.evaluated_at = -1  # the learner's step at the last evaluation
        self.evals: list[dict] = []
        self.t0, self.step0 = time.time(), 0

    def state(self) -> dict[str, Any]:
        return {"next_eval": self.next_eval, "next_checkpoint": self.next_checkpoint, "evaluated_at": self.evaluated_at,
                "evals": self.evals}

    def load(self, state: dict[str, Any]) -> None:
        self.next_eval, self.next_checkpoint = int(state["next_eval"]), int(state["next_checkpoint"])
        self.evaluated_at, self.evals = int(state["evaluated_at"]), list(state["evals"])

    def on_start(self, learner: Learner) -> None:
        self.t0, self.step0 = time.time(), learner.step

    def on_point(self, learner: Learner, step: int, metrics: dict[str, float]) -> bool:
        s = self.s
        if s.eval_every and step >= self.next_eval and step < s.total and not learner.stopped:
            self.evaluate(learner, self.next_eval if s.nominal else step)
            self.next_eval += s.eval_every
        if s.checkpoint_every and step >= self.next_checkpoint and step < s.total:
            self.next_checkpoint += s.checkpoint_every
            self.checkpoint(learner)
        return False

    def evaluate(self, learner: Learner, x: int) -> dict:
        from moma.evaluation import evaluate
        from moma.training.run import eval_point

        with learner.own_randomness():  # the last evaluation comes after learn()
            result = evaluate(learner.evaluation_policy(), learner.env_id, n_episodes=self.s.eval_episodes,
                              seed=self.s.eval_seed + learner.seed)
        elapsed = time.time() - self.t0
        extra = {}
        if self.s.nominal:
            extra = {"env_steps": learner.step, "steps_per_s": (learner.step - self.step0) / elapsed if elapsed > 0 else float("nan")}
        point = self.folder.record_eval(x, result.returns, **extra) if self.folder is not None else eval_point(x, result.returns, **extra)
        self.evals.append(point)
        self.evaluated_at = learner.step
        learner.on_evaluated(point)
        if self.verbose:
            print(f"[{learner.name} {learner.env_id} seed {learner.seed}] {learner.unit} {x}: J = {point['mean']:.1f} +- "
                  f"{point['se']:.1f} ({point['n']} episodes)", flush=True)
        return point

    def checkpoint(self, learner: Learner) -> None:
        """Save the state (with a folder); the learner's hooks run either way, so that a run's
        numbers do not depend on whether it was saved."""
        learner.prepare_checkpoint()
        if self.folder is not None:
            self.folder.save_checkpoint({"learner": learner.state_dict(), "driver": self.state()})
        learner.after_checkpoint()


def train(
    learner: Learner,
    steps: int | None = None,
    run_dir: str | Path | None = None,
    *,
    eval_every: int | None = None,
    eval_episodes: int | None = None,
    eval_seed: int | None = None,
    checkpoint_every: int | None = None,
    progress: bool | None = None,
    resume: bool = True,
    callbacks: Sequence[Callback] = (),
    folder: RunFolder | None = None,
    verbose: bool = True,
) -> TrainResult:
    """Train ``learner`` to ``steps`` of its unit (default: its config's), evaluating and
    checkpointing on its schedule (the config's, or the arguments), in ``run_dir`` when given.

    ``steps`` is the run's total, counted from the learner's step 0: a resumed run continues to
    it. ``resume``: continue from ``run_dir``'s checkpoint when there is one (else it starts over,
    emptying the folder's metrics and evaluations).

    ``run_dir`` is held for the run (``RunFolder.open``): a folder that another process is
    training in is refused with ``moma.training.run.RunBusy`` before anything in it changes. A
    finished run leaves ``record.json`` (``moma.training.record``) beside its policy.
    """
    base = learner.schedule()
    changes = {k: v for k, v in dict(total=steps, eval_every=eval_every, eval_episodes=eval_episodes, eval_seed=eval_seed,
                                     checkpoint_every=checkpoint_every).items() if v is not None}
    schedule = dataclasses.replace(base, **changes)
    if learner.nominal_checkpoints() and "checkpoint_every" not in changes:
        schedule = dataclasses.replace(schedule, checkpoint_every=schedule.eval_every)
    owned = folder is None and run_dir is not None
    if owned:  # the run's lock is held from here to folder.close (RunBusy when another process has it)
        folder = RunFolder.open(run_dir, resume=resume)
    stopping = False
    try:
        if owned:
            from moma.threads import thread_settings
            from moma.training.learner import config_to_json

            folder.write_config(config_to_json(learner.config), name=str(run_dir),
                                about={"learner": learner.name, "env_id": learner.env_id, "seed": learner.seed,
                                       "schedule": dataclasses.asdict(schedule), "threads": thread_settings()})
        if folder is not None:
            demos = learner.demos
            folder.describe_run(algorithm=learner.name, env=learner.env_id, seed=learner.seed,
                                budget={"steps": schedule.total, "unit": learner.unit}, schedule=dataclasses.asdict(schedule),
                                **({} if demos is None else {"n_trajectories": len(demos), "n_steps": demos.n_steps}))
        driver = _Driver(schedule, folder, verbose=verbose)
        state = folder.load_checkpoint() if folder is not None else None
        if state is not None:
            learner.load_state_dict(state["learner"])
            driver.load(state["driver"])
            learner.after_resume()
            if verbose:
                print(f"[{learner.name}] resumed at {learner.unit} {learner.step}", flush=True)
        # default: a bar on a terminal, unless the config says no (the offline Configs' ``progress``)
        show = (sys.stdout.isatty() and getattr(learner.config, "progress", True)) if progress is None else progress
        remaining = schedule.total - learner.step
        if remaining > 0:
            writer = [MetricsWriter(folder.logger)] if folder is not None else []  # before the driver's eval/ rows
            learner.learn(remaining, [*writer, driver, *callbacks], progress=show)
        if driver.evaluated_at != learner.step or not driver.evals:
            driver.evaluate(learner, schedule.total if schedule.nominal else learner.step)
        policy = learner.policy
        if folder is not None:
            folder.save_policy(policy)  # policy.zip: moma.load_policy
            folder.save_policy({"config": policy.config(), "state_dict": policy.state_dict()})  # policy.pt: its tensors
        last = driver.evals[-1]
        metrics = {**learner.final_metrics(), "final_return": float(last["mean"]), "final_return_se": float(last["se"]),
                   "best_return": float(max(e["mean"] for e in driver.evals)), "steps": float(learner.step)}
        if owned:
            folder.finish(metrics)  # record.json; the runner finishes the folders it owns itself
    except BaseException as err:  # Ctrl-C, SIGTERM: stop without waiting long on TensorBoard
        stopping = not isinstance(err, Exception)
        raise
    finally:
        if owned:  # the checkpoint of a finished run goes, and the lock is released
            folder.close(stopping=stopping)
    return TrainResult(learner, driver.evals, metrics, None if folder is None else folder.run_dir)
