"""Figures and a report from a store: paper-style plots, markdown and a static HTML page.

``build_report(store_dir)`` reads only what is complete (a run's status says ``complete`` and its
final.json parses), so it can run at any time, also while a sweep is writing the store, and it
skips run folders that are half written. For each sweep recorded in the store it draws the
figure (mean and standard error over seeds; J against the number of trajectories, environment
steps, rounds or the horizon; the expert's dashed line; the paper's values as crosses) and a
table putting every measured point beside the paper's value where one exists.
"""

from __future__ import annotations

import base64
import collections
import dataclasses
import datetime as _dt
import html
import io
import math
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from moma.experiments.registry import CURVE_AXES, FigureSpec, get_figure
from moma.experiments.store import RunRecord, Store
from moma.io import atomic_write_bytes, atomic_write_text

REPORT_DIR = "report"
#: Rows per curve in the tables (evenly spaced evaluation points, the last one always included).
CURVE_TABLE_POINTS = 12  # all 10 rounds of an interactive figure; a thinned 500k-step curve
X_LABELS = {
    "n_trajectories": "expert trajectories",
    "env_steps": "environment steps",
    "rounds": "rounds",
    "horizon": "horizon T",
}


@dataclasses.dataclass
class Point:
    env: str
    line: str
    x: float
    mean: float | None  # None: the paper has a value here and no run measured it
    se: float | None
    n: int
    paper: float | None = None


@dataclasses.dataclass
class Section:
    figure: FigureSpec
    scale: str | None
    points: list[Point]
    counts: collections.Counter


def collect(store: Store) -> tuple[list[Section], list[RunRecord]]:
    """The report's sections (one per sweep recorded in the store) and every readable run."""
    records = list(store.records())
    by_id = {r.run_id: r for r in records}
    sections, covered = [], set()
    for sweep in store.sweeps():
        ids = [i for i in sweep.get("runs", []) if i in by_id]
        covered.update(ids)
        figure = _figure_for(sweep.get("figure"), [by_id[i] for i in ids])
        sections.append(_section(figure, sweep.get("scale"), [by_id[i] for i in ids]))
    rest = [r for r in records if r.run_id not in covered]
    if rest:
        sections.append(_section(_figure_for(None, rest), None, rest))
    return sections, records


def _figure_for(name: str | None, records: list[RunRecord]) -> FigureSpec:
    if name:
        try:
            return get_figure(name)
        except Exception:  # a figure this process does not know: draw it generically
            pass
    specs = [r.spec for r in records if r.spec is not None]
    by_size = specs and all(s.n_trajectories is not None for s in specs)
    return FigureSpec(
        name=name or "runs",
        title=name or "Runs in this store",
        build_runs=lambda scale: [],
        x_axis="n_trajectories" if by_size else "env_steps",
        estimate_s=lambda spec, scale: 60.0,
    )


def _section(figure: FigureSpec, scale: str | None, records: list[RunRecord]) -> Section:
    counts = collections.Counter(r.state for r in records)
    values: dict[tuple[str, str, float], list[float]] = collections.defaultdict(list)
    for rec in records:
        if rec.state != "complete" or rec.spec is None or rec.final is None:
            continue
        line = figure.line(rec.spec)
        if figure.x_axis in CURVE_AXES:
            for point in rec.evals:
                if _finite(point.get("mean")) and "step" in point:
                    values[(rec.spec.env, line, float(point["step"]))].append(float(point["mean"]))
            continue
        x = figure.x_of(rec.spec)
        if figure.y_key is not None:
            y = rec.final.get(figure.y_key)
        else:
            y = rec.evals[-1].get("mean") if rec.evals else rec.final.get("eval/return")
        if x is not None and _finite(y):
            values[(rec.spec.env, line, float(x))].append(float(y))
    points = []
    for (env, line, x), ys in values.items():
        arr = np.asarray(ys, dtype=np.float64)
        se = float(arr.std(ddof=1) / math.sqrt(arr.size)) if arr.size > 1 else 0.0
        points.append(Point(env, line, x, float(arr.mean()), se, int(arr.size), _paper(figure, env, line, x)))
    measured = {(p.env, p.line, p.x) for p in points}
    for (env, line, x), value in figure.paper.items():
        if (env, line, float(x)) not in measured:
            points.append(Point(env, line, float(x), None, None, 0, float(value)))
    points.sort(key=lambda p: (p.env, p.line, p.x))
    return Section(figure, scale, points, counts)


def _paper(figure: FigureSpec, env: str, line: str, x: float) -> float | None:
    for (e, l, px), value in figure.paper.items():
        if e == env and l == line and float(px) == x:
            return float(value)
    return None


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


# -- plots -------------------------------------------------------------------------------------

def plot_section(section: Section) -> bytes | None:
    """The figure as PNG bytes (None when nothing is measured and nothing is known)."""
    if not section.points:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_spec = section.figure
    envs = list(dict.fromkeys(p.env for p in section.points))
    fig, axes = plt.subplots(1, len(envs), figsize=(5.2 * len(envs), 4.0), squeeze=False)
    for ax, env in zip(axes[0], envs):
        lines = list(dict.fromkeys(p.line for p in section.points if p.env == env))
        for i, line in enumerate(lines):
            pts = [p for p in section.points if p.env == env and p.line == line and p.mean is not None]
            color = f"C{i}"
            if pts:
                xs = np.array([p.x for p in pts])
                ys = np.array([p.mean for p in pts])
                se = np.array([p.se for p in pts])
                marker = "o" if fig_spec.x_axis not in CURVE_AXES else None
                ax.plot(xs, ys, marker=marker, color=color, label=line)
                ax.fill_between(xs, ys - se, ys + se, color=color, alpha=0.2, linewidth=0)
            ref = [p for p in section.points if p.env == env and p.line == line and p.paper is not None]
            if ref:
                ax.scatter([p.x for p in ref], [p.paper for p in ref], marker="x", s=60, color=color,
                           label=f"{line} (paper)", zorder=3)
        if env in fig_spec.expert:
            ax.axhline(fig_spec.expert[env], linestyle="--", color="black", linewidth=1.2, label="expert")
        ax.set_title(env)
        ax.set_xlabel(X_LABELS.get(fig_spec.x_axis, fig_spec.x_axis))
        ax.set_ylabel(fig_spec.y_label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(fig_spec.title)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


# -- the report --------------------------------------------------------------------------------

def build_report(store_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None) -> Path:
    """Write report.md, index.html and one PNG per figure; return the markdown's path."""
    store = Store(store_dir)
    out = Path(out_dir) if out_dir is not None else store.root / REPORT_DIR
    sections, records = collect(store)
    blocks: list[tuple] = [("h1", f"moma results: {store.root.name}")]
    counts = collections.Counter(r.state for r in records)
    stamp = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    status = ", ".join(f"{counts[s]} {s}" for s in ("complete", "running", "interrupted", "pending", "failed") if counts[s])
    blocks.append(("p", f"Store `{store.root}`, {len(records)} runs: {status or 'none yet'}. Built {stamp}; "
                        f"only complete runs are shown. Rebuild with `moma report {store.root}`."))
    for section in sections:
        fig = section.figure
        title = fig.title + (f" ({section.scale} scale)" if section.scale else "")
        blocks.append(("h2", title))
        if fig.description:
            blocks.append(("p", fig.description))
        c = section.counts
        blocks.append(("p", f"{sum(c.values())} runs: " + ", ".join(f"{n} {s}" for s, n in sorted(c.items()))))
        png = plot_section(section)
        if png is not None:
            name = f"{_slug(fig.name)}{'-' + section.scale if section.scale else ''}.png"
            atomic_write_bytes(out / name, png)
            blocks.append(("img", name, fig.title, png))
        if fig.expert:
            blocks.append(("p", "Expert: " + ", ".join(f"{e} {v:g}" for e, v in fig.expert.items()) + " (dashed line)."))
        if fig.paper_note:
            blocks.append(("p", f"Paper values: {fig.paper_note}"))
        blocks.append(("table", *_table(section)))
    failed = [r for r in records if r.state == "failed"]
    if failed:
        blocks.append(("h2", "Failed runs"))
        blocks.append(("table", ["run", "error"],
                       [[r.run_id, _one_line(r.status.get("error"))] for r in failed]))
    markdown = _markdown(blocks)
    atomic_write_text(out / "report.md", markdown)
    atomic_write_text(out / "index.html", _html(blocks))
    return out / "report.md"


def _table(section: Section) -> tuple[list[str], list[list[str]]]:
    x_label = X_LABELS.get(section.figure.x_axis, section.figure.x_axis)
    headers = ["environment", "line", x_label, f"{section.figure.y_label} (mean ± s.e.)", "seeds", "paper"]
    rows = []
    points = section.points
    if section.figure.x_axis in CURVE_AXES:
        points = _thin(points)
    for p in points:
        measured = "—" if p.mean is None else f"{p.mean:.4g} ± {p.se:.2g}"
        rows.append([p.env, p.line, f"{p.x:g}", measured, str(p.n), "—" if p.paper is None else f"{p.paper:g}"])
    return headers, rows


def _thin(points: list[Point]) -> list[Point]:
    """At most CURVE_TABLE_POINTS measured points per curve (always the last), plus every point
    the paper has a value for."""
    out = []
    groups: dict[tuple[str, str], list[Point]] = collections.defaultdict(list)
    for p in points:
        groups[(p.env, p.line)].append(p)
    for key in sorted(groups):
        pts = groups[key]
        measured = [p for p in pts if p.mean is not None]
        keep = set(np.unique(np.linspace(0, len(measured) - 1, min(len(measured), CURVE_TABLE_POINTS)).round().astype(int))) if measured else set()
        out += [p for i, p in enumerate(measured) if i in keep or p.paper is not None]
        out += [p for p in pts if p.mean is None]
    return sorted(out, key=lambda p: (p.env, p.line, p.x))


def _markdown(blocks: Iterable[tuple]) -> str:
    parts = []
    for block in blocks:
        kind = block[0]
        if kind == "h1":
            parts.append(f"# {block[1]}")
        elif kind == "h2":
            parts.append(f"## {block[1]}")
        elif kind == "p":
            parts.append(block[1])
        elif kind == "img":
            parts.append(f"![{block[2]}]({block[1]})")
        elif kind == "table":
            headers, rows = block[1], block[2]
            lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
            lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
            parts.append("\n".join(lines) if rows else "_No complete runs yet._")
    return "\n\n".join(parts) + "\n"


def _html(blocks: Iterable[tuple]) -> str:
    body = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{html.escape(block[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{html.escape(block[1])}</p>")
        elif kind == "img":
            data = base64.b64encode(block[3]).decode("ascii")
            body.append(f'<img alt="{html.escape(block[2])}" src="data:image/png;base64,{data}">')
        elif kind == "table":
            headers, rows = block[1], block[2]
            if not rows:
                body.append("<p><em>No complete runs yet.</em></p>")
                continue
            head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
            cells = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{cells}</tbody></table>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;"
             "text-align:right}th{background:#f4f4f4}img{max-width:100%}")
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>moma results</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def _one_line(text: Any) -> str:
    return " ".join(str(text or "").split())[:300]


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)
