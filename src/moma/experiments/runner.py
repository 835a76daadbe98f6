"""Running one run (in whichever process) and a whole sweep (in the driver).

``execute_job`` is what every executor runs: it takes a plain dict (picklable, so pool and Ray
workers can receive it), holds the run's lock, writes the status, resumes from the checkpoint,
calls the trainer and records its result or its failure. It never raises for a trainer's error:
the error and traceback go to status.json and log.txt and the sweep goes on.

``run_sweep`` plans a sweep against the store (skipping runs already complete), prints its size
and a time estimate, runs it on an executor with a progress bar, and returns a ``SweepSummary``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import statistics
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from moma.errors import ConfigError
from moma.experiments.registry import FigureSpec
from moma.experiments.spec import RunSpec
from moma.experiments.executors import make_executor
from moma.experiments.store import Store

#: Seconds assumed for a run when neither its figure nor the store says better.
DEFAULT_ESTIMATE_S = 60.0


from moma.experiments.jobs import _final_metrics, execute_job, make_job, record_lost  # noqa: F401  (re-exported)


# ---------------------------------------------------------------------------------------------
# Sweeps


@dataclasses.dataclass
class SweepPlan:
    """What a sweep will do: its runs, those already complete, and how long the rest may take."""

    specs: list[RunSpec]
    complete: list[str]
    todo: list[RunSpec]
    estimate_s: float  # wall-clock, for the given number of workers
    serial_s: float  # sum over the runs to do
    measured: int  # how many of the per-run estimates come from runs timed in this store
    workers: int

    def describe(self, name: str = "sweep", executor: str = "") -> str:
        total, done, todo = len(self.specs), len(self.complete), len(self.todo)
        on = f" on {self.workers} worker{'s' if self.workers != 1 else ''}" + (f" ({executor})" if executor else "")
        head = f"{name}: {total} runs, {done} already complete, {todo} to run{on}"
        if not todo:
            return head + "; nothing to do"
        source = f"{self.measured} from runs timed in this store" if self.measured else "figure's estimates"
        return (
            f"{head}; estimated {format_seconds(self.estimate_s)} on this machine "
            f"({format_seconds(self.serial_s)} of run time, ~{format_seconds(self.serial_s / todo)} a run; {source})"
        )


def plan_sweep(
    specs: Sequence[RunSpec],
    store: Store,
    workers: int = 1,
    figure: FigureSpec | None = None,
    scale: str = "quick",
) -> SweepPlan:
    specs = list(specs)
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise ConfigError("the sweep lists a run twice")
    complete = [s.run_id for s in specs if store.state(s.run_id) == "complete"]
    done = set(complete)
    todo = [s for s in specs if s.run_id not in done]
    measured = _measured_durations(store)
    estimates, n_measured = [], 0
    for spec in todo:
        key = (spec.algorithm, spec.env, _canon(spec.overrides))
        if key in measured:
            estimates.append(statistics.median(measured[key]))
            n_measured += 1
        elif figure is not None:
            estimates.append(float(figure.estimate_s(spec, scale)))
        else:
            estimates.append(DEFAULT_ESTIMATE_S)
    serial = float(sum(estimates))
    workers = max(1, workers)
    wall = max(serial / min(workers, max(len(todo), 1)), max(estimates, default=0.0))
    return SweepPlan(specs, complete, todo, wall, serial, n_measured, workers)


def _measured_durations(store: Store) -> dict[tuple, list[float]]:
    """Durations of runs completed in one go in this store, by (algorithm, env, overrides):
    the data size and seed change a run's time little, the overrides (steps) change it a lot."""
    out: dict[tuple, list[float]] = {}
    for rec in store.records(with_results=False):
        st = rec.status
        if rec.spec is None or rec.state != "complete" or st.get("starts") != 1 or st.get("resumed"):
            continue
        if isinstance(st.get("duration_s"), (int, float)):
            key = (rec.spec.algorithm, rec.spec.env, _canon(rec.spec.overrides))
            out.setdefault(key, []).append(float(st["duration_s"]))
    return out


def _canon(d: dict) -> str:
    import json

    return json.dumps(d, sort_keys=True)


@dataclasses.dataclass
class SweepSummary:
    """The result of ``run_sweep``."""

    store: Path
    total: int
    skipped: list[str]  # already complete before the sweep
    completed: list[str]  # completed by this sweep
    failed: list[tuple[str, str]]  # (run_id, error)
    busy: list[str]  # held by another process (another sweep on the same store)
    elapsed_s: float
    outcomes: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failed and not self.busy

    def describe(self) -> str:
        lines = [
            f"{len(self.completed)} runs completed, {len(self.skipped)} already complete, "
            f"{len(self.failed)} failed"
            + (f", {len(self.busy)} busy in another process" if self.busy else "")
            + f" in {format_seconds(self.elapsed_s)}; results in {self.store}"
        ]
        if self.failed:
            lines.append("failed runs (error and traceback in runs/<id>/status.json and log.txt):")
            lines += [f"  {run_id}: {error}" for run_id, error in self.failed]
        return "\n".join(lines)


def run_sweep(
    specs: Iterable[RunSpec],
    store_dir: str | os.PathLike,
    executor: str | Any = "local",
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    retries: int = 1,
    figure: FigureSpec | None = None,
    scale: str | None = None,
    progress: bool = True,
    console: Any = None,
    print_plan: bool = True,
    trusted: bool = False,
) -> SweepSummary:
    """Run every spec not yet complete in ``store_dir``; return what happened.

    executor: "inprocess", "local" (a process pool, the default), "ray", or an executor object
        (``moma.experiments.executors``). workers: pool size or Ray CPUs (default: the cores).
    retries: how often a run whose worker process died is tried again (Ray: task retries).
        A trainer's exception is not retried: it is recorded and the sweep goes on.
    figure, scale: recorded in the store for the report, and used for the time estimate.
    trusted: runs whose spec pins its data file's SHA-256 (the paper's figures) read the file even
        when its digest differs (it is unpickled: only for files you trust). Run ids are unchanged.
    """

    specs = list(specs)
    store = Store(store_dir)
    exe = make_executor(executor, workers=workers, ray_address=ray_address, retries=retries)
    plan = plan_sweep(specs, store, exe.workers, figure, scale or "quick")
    # Jobs first: an unknown trainer is an error before anything is written.
    jobs = [make_job(s, store, exe.threads_per_run, exe.capture, trusted=trusted) for s in plan.todo]
    for spec in plan.todo:
        store.add(spec)
    store.add_sweep(figure.name if figure else None, scale, [s.run_id for s in specs])
    console = console or _console()
    if print_plan:
        name = f"{figure.name} ({scale})" if figure else "sweep"
        console.print(plan.describe(name, exe.name), highlight=False, soft_wrap=True)

    summary = SweepSummary(store.root, len(specs), list(plan.complete), [], [], [], 0.0)
    t0 = time.time()
    with _progress(console, len(jobs), progress) as advance:

        def on_outcome(outcome: dict[str, Any]) -> None:
            summary.outcomes[outcome["run_id"]] = outcome
            state = outcome["state"]
            if state == "complete":
                summary.completed.append(outcome["run_id"])
            elif state == "busy":
                summary.busy.append(outcome["run_id"])
            else:
                summary.failed.append((outcome["run_id"], outcome.get("error", state)))
            advance(len(summary.completed), len(summary.failed))

        if jobs:
            exe.run(jobs, store, on_outcome)
    summary.elapsed_s = time.time() - t0
    return summary


def _console():
    from moma.console import console

    return console


@contextlib.contextmanager
def _progress(console, total: int, enabled: bool):
    """A rich progress bar over the sweep: runs done and failed, elapsed time, ETA."""
    if not enabled or total == 0:
        yield lambda done, failed: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = [
        TextColumn("[bold]runs"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("[green]{task.fields[done]} done[/] [red]{task.fields[failed]} failed[/]"),
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("runs", total=total, done=0, failed=0)

        def advance(done: int, failed: int) -> None:
            bar.update(task, completed=done + failed, done=done, failed=failed)

        yield advance


def format_seconds(seconds: float) -> str:
    seconds = max(0.0, float(seconds))
    if not math.isfinite(seconds):
        return "?"
    if seconds < 60:
        return f"{seconds:.0f}s"
    minutes, sec = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes}m {sec:02d}s"
    hours, minutes = divmod(minutes, 60)
    if hours < 48:
        return f"{hours}h {minutes:02d}m"
    return f"{hours / 24:.1f} days"


def reproduce_figure(
    name: str,
    scale: str = "quick",
    executor: str | Any = "local",
    out: str | os.PathLike | None = None,
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    retries: int = 1,
    progress: bool = True,
    console: Any = None,
    trusted: bool = False,
) -> tuple[SweepSummary, Path]:
    """Run (or resume) a figure's sweep into ``out`` and build its report; what ``moma reproduce`` does.

    trusted: read the paper's data files found even when they are not the release's (``run_sweep``).

    Raises ``TrainerNotAvailable`` before writing anything when the figure's trainers are missing.
    """
    from moma.experiments.registry import check_trainers, get_figure
    from moma.experiments.report import build_report

    figure = get_figure(name)
    specs = figure.runs(scale)
    check_trainers([s.algorithm for s in specs], f"figure {name!r}")
    out = Path(out) if out is not None else Path("moma-runs") / f"{name}-{scale}"
    summary = run_sweep(specs, out, executor, workers=workers, ray_address=ray_address, retries=retries,
                        figure=figure, scale=scale, progress=progress, console=console, trusted=trusted)
    return summary, build_report(out)
