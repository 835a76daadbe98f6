"""Experiments at scale: sweeps of training runs, a results store, executors and reports.

A sweep is a list of ``RunSpec`` (algorithm, environment, data, number of trajectories, seed,
config overrides, ``trusted``). Each run gets a folder of the store named by its content-derived
id (``moma.experiments.store`` describes the layout). ``run_sweep`` skips what is complete,
resumes what was interrupted from its checkpoint, records failures and goes on; it runs in this
process, in a local process pool (default) or on Ray. ``build_report`` draws the figures and
writes the report; ``moma reproduce FIGURE`` and ``moma report DIR`` do both from the shell.

The trainer contract (what an algorithm provides to be swept)
-------------------------------------------------------------
A trainer is a top-level function ``train_run(spec: RunSpec, ctx: RunContext) -> dict[str,
float]``, registered by its import path: ``register_trainer("mine", "mypackage.trainers:train_run")``
(the paper's algorithms are pre-registered at ``moma.experiments.trainers:train_run``, which builds their learners through the public API; workers import
the path themselves). It must:

1. Take every hyperparameter from ``cfg = ctx.config(Config())``: the spec's overrides applied to
   the paper's defaults (unknown fields are an error); the resolved config lands in config.json.
2. Draw all randomness from ``spec.seed`` (``moma.seeding``), so a spec always gives the same
   numbers whatever the executor; read data from ``spec.data`` (``spec.trusted`` allows pickle),
   keep ``spec.n_trajectories`` of it.
3. Log per-update metrics with ``ctx.logger.log(step, {...})`` (``train/`` prefix by default; an
   inner SB3 learner: ``model.set_logger(ctx.logger.sb3_logger())``).
4. Record each evaluation with ``ctx.record_eval(step, episode_returns)``; ``step`` is the x of
   curve figures (environment steps or rounds), and the last evaluation is the point of
   data-size figures (or name a final metric in ``FigureSpec.y_key``).
5. Resume: call ``ctx.save_checkpoint(state)`` now and then with everything needed to continue
   (weights, optimiser, replay buffer, step, generator states), and start with
   ``state = ctx.load_checkpoint()`` (None on a fresh start). Metrics and evaluations logged
   after the last checkpoint are dropped on resume, so continuing from ``state`` logs them again
   exactly once.
6. Save the final policy with ``ctx.save_policy(obj)`` and return the final metrics (numbers).
   Raise on error: the runner records the error and traceback and the sweep goes on.
   Print freely (pool and Ray workers send it to the run's log.txt).

A figure (``register_figure(name, FigureSpec(...))``) builds the RunSpecs of a scale ("quick" or
"paper") and says how to draw them: see ``moma.experiments.registry.FigureSpec`` and
``moma.experiments.figures`` for the paper's.
"""

from moma.experiments.context import RunContext
from moma.experiments.executors import InProcessExecutor, LocalPoolExecutor, RayExecutor
from moma.experiments.registry import (
    FigureSpec,
    TrainerNotAvailable,
    figure_names,
    get_figure,
    register_figure,
    register_trainer,
)
from moma.experiments.report import build_report
from moma.experiments.runner import SweepSummary, plan_sweep, reproduce_figure, run_sweep
from moma.experiments.spec import RunSpec
from moma.experiments.store import Store

__all__ = [
    "FigureSpec",
    "InProcessExecutor",
    "LocalPoolExecutor",
    "RayExecutor",
    "RunContext",
    "RunSpec",
    "Store",
    "SweepSummary",
    "TrainerNotAvailable",
    "build_report",
    "figure_names",
    "get_figure",
    "plan_sweep",
    "register_figure",
    "register_trainer",
    "reproduce_figure",
    "run_sweep",
]
