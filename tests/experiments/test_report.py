"""Reports from a store written by hand: the numbers in the tables are the ones computed here."""

from __future__ import annotations

import base64
import json
import math

import pytest

from moma.experiments import FigureSpec, RunSpec, Store, build_report, get_figure, registry
from moma.io import atomic_write_json


@pytest.fixture(autouse=True)
def _own_figures(monkeypatch):
    get_figure("toy")  # the built-in figures are registered; the test's own go in a copy
    monkeypatch.setattr(registry, "_FIGURES", dict(registry._FIGURES))


def register_figure(name, figure):
    registry.register_figure(name, figure)


def _complete(store: Store, spec: RunSpec, evals: list[tuple[int, float]], final: dict | None = None):
    run_dir = store.add(spec)
    with open(run_dir / "evals.jsonl", "w") as handle:
        for step, mean in evals:
            handle.write(json.dumps({"step": step, "mean": mean, "returns": [mean]}) + "\n")
    atomic_write_json(run_dir / "final.json", {"metrics": final or {}})
    store.update_status(spec.run_id, state="complete")


def _points_figure():
    return FigureSpec(
        name="synthetic-points",
        title="Synthetic: J against trajectories",
        build_runs=lambda scale: [],
        x_axis="n_trajectories",
        estimate_s=lambda spec, scale: 1.0,
        expert={"env-a": 10.0},
        paper={("env-a", "alg", 5): 7.5, ("env-a", "alg", 25): 9.9},
        paper_note="made up",
    )


@pytest.fixture
def store(tmp_path):
    register_figure("synthetic-points", _points_figure())
    store = Store(tmp_path / "store")
    specs = []
    for seed, (y5, y10) in enumerate([(4.0, 8.0), (6.0, 9.0), (5.0, 10.0)]):
        for n, y in ((5, y5), (10, y10)):
            spec = RunSpec("alg", "env-a", seed=seed, n_trajectories=n)
            # Only the last evaluation counts for a data-size figure.
            _complete(store, spec, [(100, -50.0), (200, y)])
            specs.append(spec)
    # Runs the report must leave out: failed, still running, half written.
    failed = RunSpec("alg", "env-a", seed=9, n_trajectories=5)
    store.add(failed)
    store.update_status(failed.run_id, state="failed", error="RuntimeError: boom\nsecond line")
    running = RunSpec("alg", "env-a", seed=10, n_trajectories=5)
    store.add(running)
    store.update_status(running.run_id, state="running", host="elsewhere", pid=1)
    (store.run_dir(running.run_id) / "evals.jsonl").write_text('{"step": 100, "mean": 1e9}\n{"step": 2')
    (store.runs_dir / "torn").mkdir()
    store.add_sweep("synthetic-points", "quick", [s.run_id for s in specs + [failed, running]] + ["torn"])
    return store


def test_point_figure_tables_put_each_point_beside_the_paper(store):
    path = build_report(store.root)
    text = path.read_text()
    se5 = math.sqrt(((4 - 5) ** 2 + (6 - 5) ** 2 + 0) / 2) / math.sqrt(3)  # std(ddof=1)/sqrt(n)
    se10 = math.sqrt(((8 - 9) ** 2 + 0 + (10 - 9) ** 2) / 2) / math.sqrt(3)
    assert f"| env-a | alg | 5 | 5 ± {se5:.2g} | 3 | 7.5 |" in text
    assert f"| env-a | alg | 10 | 9 ± {se10:.2g} | 3 | — |" in text
    assert "| env-a | alg | 25 | — | 0 | 9.9 |" in text  # a paper point nobody measured yet
    assert "1e+09" not in text  # the running run is not read
    assert "8 runs: 6 complete, 1 failed, 1 running" in text
    assert "| alg-env-a-n5-s9-" in text and "RuntimeError: boom second line" in text
    assert "Expert: env-a 10 (dashed line)." in text and "Paper values: made up" in text
    png = path.parent / "synthetic-points-quick.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = (path.parent / "index.html").read_text()
    assert base64.b64encode(png.read_bytes()).decode()[:200] in html  # the plot is embedded
    assert "<td>7.5</td>" in html


def test_curve_figures_and_runs_without_a_figure(tmp_path):
    register_figure("synthetic-curve", FigureSpec(
        name="synthetic-curve", title="Synthetic curves", build_runs=lambda scale: [],
        x_axis="env_steps", estimate_s=lambda spec, scale: 1.0, paper={("e", "sqil", 300): 4.0},
    ))
    store = Store(tmp_path)
    ids = []
    for seed, ys in enumerate([(1.0, 2.0, 3.0), (3.0, 4.0, 5.0)]):
        spec = RunSpec("sqil", "e", seed=seed, n_trajectories=5)
        _complete(store, spec, list(zip((100, 200, 300), ys)))
        ids.append(spec.run_id)
    store.add_sweep("synthetic-curve", "paper", ids)
    loose = RunSpec("bc", "e", seed=0, n_trajectories=3)  # run by run_sweep without a figure
    _complete(store, loose, [(10, 1.5)])
    text = build_report(store.root).read_text()
    assert "| e | sqil | 100 | 2 ± 1 | 2 | — |" in text
    assert "| e | sqil | 300 | 4 ± 1 | 2 | 4 |" in text
    assert "## Runs in this store" in text and "| e | bc | 3 | 1.5 ± 0 | 1 | — |" in text


def test_an_empty_store_still_gives_a_report(tmp_path):
    Store(tmp_path).runs_dir.mkdir(parents=True)
    text = build_report(tmp_path).read_text()
    assert "0 runs: none yet" in text
