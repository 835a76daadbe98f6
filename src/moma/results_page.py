"""The results page's tables and figures, made from the run records of a results tree.

Runs are grouped into results: the same algorithm, environment, data size, budget and config,
over seeds. A result's row gives every seed's return (a finished run's final return; a partial
record's last evaluation so far, with its step), the mean ± standard error over seeds, and the
interquartile mean (IQM) with a 95% stratified-bootstrap interval computed with ``rliable``
(Agarwal et al., 2021: "Deep RL at the edge of the statistical precipice"), with n beside it;
with fewer than 5 runs the interval is marked rough. The paper's value stands beside it, read
from the paper's released curves (``results/paper/paper_curves.json``) and cited to its figure.

``results_table`` and ``curves_png`` are what the docs build calls (``docs/hooks.py``), so that the
page cannot disagree with ``results/``.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from moma.results import default_results_dir, read_records

#: the copy of the paper's released curves, kept beside the records
PAPER_FILE = Path("paper") / "paper_curves.json"
#: fewer runs than this, and an interval is rough
ROUGH_BELOW = 5
#: bootstrap replications and seed: the same records always give the same page
BOOTSTRAP_REPS = 5000
BOOTSTRAP_SEED = 0
OFFLINE = ("bc", "advil", "valuedice")
ONLINE = ("gail", "sqil", "adril")
ONLINE_STEP = 25_000  # the paper's online curves: one point every 25k environment steps
WHERE = {
    "offline": "the paper's offline figure, 5 runs",
    "online": "the paper's online figure, 5 runs",
    "sampling": "Figure 7 of the supplementary, 5 runs",
    "lunarlander": "Figure 8 of the supplementary, 5 runs, round means",
}
UNAVAILABLE = "paper values unavailable"


@dataclass
class Result:
    """One result: the runs of one algorithm, environment, data size, budget and config."""

    algorithm: str
    env: str
    n_trajectories: int | None
    budget: Mapping[str, Any] | None
    records: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.records)

    @property
    def values(self) -> np.ndarray:
        """Each run's return: the final one, or a partial record's last evaluation so far."""
        return np.array([_final(r) for r in self.records], dtype=float)

    @property
    def partial(self) -> bool:
        return any(r.get("partial") for r in self.records)

    def label(self) -> str:
        data = "" if self.n_trajectories is None else f", {self.n_trajectories} trajectories"
        return f"{self.algorithm}, {_short_env(self.env)}{data}"


def _final(record: Mapping[str, Any]) -> float:
    final = record["final"].get("final_return")
    if final is None and record["evals"]:
        final = record["evals"][-1].get("mean")
    return float("nan") if final is None else float(final)


def _config_key(record: Mapping[str, Any]) -> str:
    config = {k: v for k, v in record["config"].items() if k not in ("progress", "log_every", "checkpoint_every")}
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:12]


def group_results(records: Iterable[Mapping[str, Any]]) -> list[Result]:
    """The records grouped into results (seeds of one configuration), in a stable order."""
    groups: dict[tuple, Result] = {}
    for record in records:
        budget = record.get("budget")
        key = (record["algorithm"], record["env"], record["n_trajectories"] if record["n_trajectories"] is not None else -1,
               json.dumps(budget, sort_keys=True), _config_key(record))
        if key not in groups:
            groups[key] = Result(record["algorithm"], record["env"], record["n_trajectories"], budget)
        groups[key].records.append(dict(record))
    for result in groups.values():
        result.records.sort(key=lambda r: r["seed"])
    return [groups[k] for k in sorted(groups)]


# -- over seeds ------------------------------------------------------------------------------------


def mean_se(values: np.ndarray) -> tuple[float, float | None]:
    """The mean and its standard error over runs (None for one run: no spread to estimate)."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return float(values.mean()), None
    return float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))


def iqm_interval(values: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """The interquartile mean of ``values`` (one task, one value per run) and its 95% stratified-
    bootstrap interval, by ``rliable`` with a fixed seed: (iqm, low, high)."""
    from rliable import library as rly
    from rliable import metrics

    scores = {"runs": np.asarray(values, dtype=float).reshape(-1, 1)}
    with warnings.catch_warnings():  # arch's note that RandomState is on its way out
        warnings.simplefilter("ignore", FutureWarning)
        point, interval = rly.get_interval_estimates(
            scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
            random_state=np.random.RandomState(seed))
    return float(point["runs"][0]), float(interval["runs"][0, 0]), float(interval["runs"][1, 0])


# -- the paper -------------------------------------------------------------------------------------


def load_paper(results_dir: str | os.PathLike | None = None) -> dict[str, Any] | None:
    """The paper's released curves (the copy in the results tree), or None where it is absent."""
    root = Path(results_dir) if results_dir is not None else default_results_dir()
    path = root / PAPER_FILE
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def paper_curve(paper: Mapping[str, Any] | None, result: Result) -> tuple[np.ndarray, np.ndarray, np.ndarray, str] | None:
    """The paper's curve for ``result``: (x, mean, standard error, where in the paper), x in the
    result's own unit (trajectories for the offline figure, environment steps, rounds), or None."""
    if paper is None:
        return None
    env = paper.get(result.env)
    if result.env.startswith("moma/LunarLanderTruncated"):
        env = paper.get("LunarLander-v2_truncated")
        if env is None or f"{result.algorithm}_mean" not in env:
            return None
        mean = np.array(env[f"{result.algorithm}_mean"], dtype=float)
        return np.arange(len(mean)), mean, np.full(len(mean), np.nan), WHERE["lunarlander"]
    if not isinstance(env, dict):
        return None
    name, where = result.algorithm, None
    if result.algorithm == "adril" and result.env == "AntBulletEnv-v0":
        balanced = all(r["config"].get("sampling") == "balanced" for r in result.records)
        name, where = ("adrilb" if balanced else "adril"), WHERE["sampling"] + (" and the online figure" if balanced else "")
    curve = env.get(name)
    if not isinstance(curve, dict):
        return None
    mean, se = np.array(curve["mean"], dtype=float), np.array(curve["stderr"], dtype=float)
    if result.algorithm in OFFLINE:
        return np.arange(len(mean)) * 5, mean, se, WHERE["offline"]
    return np.arange(len(mean)) * ONLINE_STEP, mean, se, where or WHERE["online"]


def paper_value(paper: Mapping[str, Any] | None, result: Result) -> str:
    """The paper's number to compare ``result`` with, and where it is, as a table cell."""
    if paper is None:
        return UNAVAILABLE
    curve = paper_curve(paper, result)
    if curve is None:
        return "not in the paper's released curves"
    x, mean, se, where = curve
    if result.algorithm in OFFLINE:
        if result.n_trajectories not in set(x.tolist()):
            return "not in the paper's figure"
        i = int(np.flatnonzero(x == result.n_trajectories)[0])
        at = f"{result.n_trajectories} trajectories"
    else:
        budget = (result.budget or {}).get("steps")
        if budget is None:
            return "not in the paper's released curves"
        i = int(np.searchsorted(x, budget, side="right") - 1)
        i = max(0, min(i, len(x) - 1))
        at = f"at {_steps(int(x[i]))}" + ("" if int(x[i]) == budget else ", its last point")
    error = "" if math.isnan(se[i]) else f" ± {se[i]:.1f}"
    return f"{mean[i]:.1f}{error} ({where}; {at})"


# -- the table -------------------------------------------------------------------------------------


def _short_env(env: str) -> str:
    return env.replace("BulletEnv-v0", "").replace("moma/", "")


def _steps(n: int) -> str:
    return f"{n // 1000}k" if n >= 1000 and n % 1000 == 0 else str(n)


def _seed_cell(record: Mapping[str, Any]) -> str:
    value = _final(record)
    text = f"{value:.1f}"
    if record.get("partial"):
        budget = (record.get("budget") or {}).get("steps")
        last = (record.get("snapshot") or {}).get("last_step")
        where = "no evaluation yet" if last is None else f"at {_steps(last)}" + (f" of {_steps(budget)}" if budget else "")
        state = (record.get("snapshot") or {}).get("state")
        going = {"running": "still running", "complete": "finished before records"}.get(state, state or "not finished")
        text = f"{text} ({where}; partial, {going})" if last is not None else f"({where}; partial, {going})"
    return f"s{record['seed']}: {text}"


def _budget(result: Result) -> str:
    if not result.budget:
        return "—"
    unit = result.budget.get("unit") or "steps"
    return f"{_steps(int(result.budget['steps']))} {unit}"


def results_table(records: list[dict[str, Any]], paper: Mapping[str, Any] | None) -> str:
    """The markdown table of every result in ``records``, beside the paper's value."""
    if not records:
        return "*No run records yet.*"
    rows = ["| result | budget | per seed | mean ± s.e. over seeds | IQM [95% CI] (n) | paper |",
            "|---|---|---|---|---|---|"]
    for result in group_results(records):
        values = result.values
        finite = values[np.isfinite(values)]
        if len(finite) == 0:
            mean_cell = iqm_cell = "no evaluation yet"
        else:
            mean, se = mean_se(finite)
            mean_cell = f"{mean:.1f}" + (f" ± {se:.1f}" if se is not None else " (one run: no s.e.)")
            iqm, low, high = iqm_interval(finite)
            rough = "; rough: fewer than 5 runs" if len(finite) < ROUGH_BELOW else ""
            if len(finite) == 1:
                iqm_cell = f"{iqm:.1f} (n = 1: no interval from one run)"
            else:
                iqm_cell = f"{iqm:.1f} [{low:.1f}, {high:.1f}] (n = {len(finite)}{rough})"
        seeds = "<br>".join(_seed_cell(r) for r in result.records)
        rows.append(f"| {result.label()} | {_budget(result)} | {seeds} | {mean_cell} | {iqm_cell} | "
                    f"{paper_value(paper, result)} |")
    return "\n".join(rows)


# -- the figure ------------------------------------------------------------------------------------


def curves_png(records: list[dict[str, Any]], paper: Mapping[str, Any] | None) -> bytes:
    """A PNG of every result's learning curve over seeds (mean, and ± s.e. where two or more
    runs have the point) against the paper's: its curve for the online learners, its value at the
    result's data size, as a band at the end of the budget, for the offline ones."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    results = [r for r in group_results(records) if any(rec["evals"] for rec in r.records)]
    cols = min(3, max(1, len(results)))
    rows = max(1, math.ceil(len(results) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax in axes.flat[len(results):]:
        ax.axis("off")
    if not results:
        axes[0, 0].text(0.5, 0.5, "no run records with evaluations yet", ha="center", va="center")
    for ax, result in zip(axes.flat, results):
        steps = sorted({p["step"] for rec in result.records for p in rec["evals"]})
        at = {s: [p["mean"] for rec in result.records for p in rec["evals"] if p["step"] == s and p.get("mean") is not None]
              for s in steps}
        xs = np.array([s for s in steps if at[s]], dtype=float)
        means = np.array([np.mean(at[s]) for s in steps if at[s]])
        ses = np.array([np.std(at[s], ddof=1) / math.sqrt(len(at[s])) if len(at[s]) > 1 else np.nan for s in steps if at[s]])
        label = f"moma (n = {result.n}{', partial' if result.partial else ''})"
        ax.plot(xs, means, "o-", color="C0", label=label, markersize=3)
        if np.isfinite(ses).any():
            ax.fill_between(xs, means - ses, means + ses, color="C0", alpha=0.2)
        curve = paper_curve(paper, result)
        if curve is not None:
            x, mean, se, where = curve
            if result.algorithm in OFFLINE:
                hit = np.flatnonzero(x == result.n_trajectories) if result.n_trajectories is not None else []
                if len(hit):
                    i = int(hit[0])
                    end = float((result.budget or {}).get("steps") or xs.max())
                    ax.axhline(mean[i], color="C3", ls="--", lw=1, label=f"paper at {result.n_trajectories} trajectories")
                    ax.axhspan(mean[i] - se[i], mean[i] + se[i], color="C3", alpha=0.12)
                    ax.axvline(end, color="grey", ls=":", lw=1, label=f"the budget ({_steps(int(end))})")
                    ax.set_xlim(0, end * 1.03)
            else:
                ax.plot(x, mean, "s--", color="C3", markersize=3, lw=1, label="paper")
                if np.isfinite(se).any():
                    ax.fill_between(x, mean - se, mean + se, color="C3", alpha=0.12)
        if paper is None:
            ax.text(0.02, 0.02, UNAVAILABLE, transform=ax.transAxes, fontsize=8, color="C3")
        expert = (paper or {}).get(result.env, {}).get("expert") if isinstance((paper or {}).get(result.env), dict) else None
        if expert is not None:
            ax.axhline(expert, color="k", ls=":", lw=0.8, label=f"expert ({expert:.0f})")
        ax.set_title(result.label(), fontsize=10)
        ax.set_xlabel((result.budget or {}).get("unit") or "steps")
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: _steps(int(v)) if v >= 1000 else f"{v:g}"))
        ax.set_ylabel("J(π)")
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    # no timestamp in the file: the same records give the same bytes
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def page_parts(results_dir: str | os.PathLike | None = None) -> tuple[str, bytes]:
    """The table and the figure of a results tree (default: the repository's ``results/``)."""
    root = Path(results_dir) if results_dir is not None else default_results_dir()
    records = read_records(root) if root.is_dir() else []
    paper = load_paper(root)
    return results_table(records, paper), curves_png(records, paper)
