"""The results page from the records: its table and curves follow results/ (the docs hook makes
them at build time), its statistics are rliable's, and the paper's values come from one file."""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from moma.results import read_records
from moma.training.record import read_record, write_record

pytest.importorskip("rliable")
from moma import results_page as P  # noqa: E402  (after the skip: the page needs rliable)

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
DOCS = ROOT / "docs"
VALUEDICE = "valuedice-HalfCheetahBulletEnv-v0-n5-s0-1b1fe32c"


def _hooks():
    spec = importlib.util.spec_from_file_location("moma_docs_hooks_results", DOCS / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _record(seed: int, means: list[float], *, algorithm="valuedice", n=5, steps=500_000, partial=False) -> dict:
    """A record of the committed ValueDICE run's form, with its evaluations replaced."""
    record = copy.deepcopy(read_record(RESULTS / f"{VALUEDICE}.json"))
    evals = [{"step": 25_000 * (i + 1), "returns": [m, m], "mean": m, "std": 0.0, "se": 0.0, "n": 2} for i, m in enumerate(means)]
    record.update(run_id=f"{algorithm}-test-n{n}-s{seed}", seed=seed, algorithm=algorithm, n_trajectories=n, evals=evals,
                  budget={"steps": steps, "unit": "updates"},
                  final={"final_return": means[-1], "best_return": max(means), "steps": float(evals[-1]["step"])})
    if partial:
        record["snapshot"] = {"checkpoint": True, "state": "running", "last_step": evals[-1]["step"]}
    else:
        record.pop("partial", None)
        record.pop("snapshot", None)
    return record


def _tree(tmp_path: Path, records: list[dict], paper: bool = True) -> Path:
    tree = tmp_path / "results"
    tree.mkdir()
    for record in records:
        write_record(tree / f"{record['run_id']}.json", record)
    if paper:
        (tree / "paper").mkdir()
        shutil.copy(RESULTS / P.PAPER_FILE, tree / P.PAPER_FILE)
    return tree


def _page(hooks, markdown: str) -> str:
    page = SimpleNamespace(file=SimpleNamespace(src_uri="results.md"))
    return hooks.on_page_markdown(markdown, page, {}, None)


def test_mean_se_and_iqm_by_hand():
    values = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    mean, se = P.mean_se(values)
    assert mean == 22.0 and se == pytest.approx(np.std(values, ddof=1) / math.sqrt(5))
    assert P.mean_se(np.array([7.0])) == (7.0, None)
    iqm, low, high = P.iqm_interval(values)
    assert iqm == pytest.approx(3.0)  # the middle of five after a quarter off each end: (2 + 3 + 4) / 3
    assert low <= iqm <= high and 1.0 <= low and high <= 100.0
    assert P.iqm_interval(values) == (iqm, low, high)  # a fixed bootstrap seed: the same page every build
    assert P.iqm_interval(np.array([5.0, 5.0, 5.0])) == (5.0, 5.0, 5.0)


def test_the_hook_follows_a_record_added_to_the_tree(tmp_path, monkeypatch):
    tree = _tree(tmp_path, [_record(0, [100.0, 300.0])])
    monkeypatch.setenv("MOMA_RESULTS_DIR", str(tree))
    hooks = _hooks()
    page = _page(hooks, "before\n\n<!-- results-table -->\n\n<!-- results-figure -->\n")
    assert "<!-- results" not in page
    assert "| valuedice, HalfCheetah, 5 trajectories | 500k updates | s0: 300.0 | 300.0 (one run: no s.e.) |" in page
    assert "n = 1: no interval from one run" in page
    assert "376.2 ± 195.6 (the paper's offline figure, 5 runs; 5 trajectories)" in page
    assert "![learning curves over seeds, from the run records, against the paper's](img/results-curves.png)" in page
    # a second seed added to the tree: the next build's page says so
    write_record(tree / "valuedice-test-n5-s1.json", _record(1, [50.0, 500.0]))
    hooks.on_pre_build({})
    page = _page(hooks, "<!-- results-table -->")
    row = next(line for line in page.splitlines() if line.startswith("| valuedice, HalfCheetah, 5 trajectories"))
    assert "s0: 300.0<br>s1: 500.0" in row and "400.0 ± 100.0" in row
    assert "(n = 2; rough: fewer than 5 runs)" in row


def test_the_hook_serves_the_curves_it_draws(tmp_path, monkeypatch):
    from mkdocs.structure.files import Files

    tree = _tree(tmp_path, [_record(0, [100.0, 300.0])])
    monkeypatch.setenv("MOMA_RESULTS_DIR", str(tree))
    monkeypatch.setenv("MOMA_DOCS_WITHOUT_KATEX", "1")
    hooks = _hooks()
    # what File.generated reads of MkDocs' config
    config = SimpleNamespace(site_dir=str(tmp_path / "site"), use_directory_urls=True, plugins=SimpleNamespace(_current_plugin=None))
    files = hooks.on_files(Files([]), config)
    png = files.get_file_from_path(hooks.RESULTS_PNG).content_bytes
    assert png.startswith(b"\x89PNG") and png == P.page_parts(tree)[1]  # the same records, the same bytes


def test_five_runs_give_a_firm_interval_and_partial_runs_say_so(tmp_path):
    records = [_record(s, [float(100 * s), float(200 * s)]) for s in range(5)]
    records.append(_record(0, [10.0], algorithm="advil", n=10, steps=50_000, partial=True))
    table = P.results_table(records, P.load_paper(RESULTS))
    rows = {line.split(" | ")[0]: line for line in table.splitlines()[2:]}
    five = rows["| valuedice, HalfCheetah, 5 trajectories"]
    assert "400.0 ± 141.4" in five and "(n = 5)" in five and "rough" not in five
    partial = rows["| advil, HalfCheetah, 10 trajectories"]
    assert "s0: 10.0 (at 25k of 50k; partial, still running)" in partial
    assert "1344.4 ± 159.0 (the paper's offline figure, 5 runs; 10 trajectories)" in partial


def test_online_results_meet_the_papers_curve_at_their_budget():
    paper = P.load_paper(RESULTS)
    result = P.Result("adril", "HalfCheetahBulletEnv-v0", 5, {"steps": 150_000, "unit": "env steps"})
    assert P.paper_value(paper, result) == "2175.6 ± 6.9 (the paper's online figure, 5 runs; at 150k)"
    result.budget = {"steps": 500_000, "unit": "env steps"}  # the released curves end at 475k
    assert P.paper_value(paper, result) == "2149.9 ± 10.8 (the paper's online figure, 5 runs; at 475k, its last point)"
    balanced = P.Result("adril", "AntBulletEnv-v0", 20, {"steps": 500_000, "unit": "env steps"},
                        records=[{"config": {"sampling": "balanced"}}])
    assert "Figure 7 of the supplementary, 5 runs and the online figure" in P.paper_value(paper, balanced)
    assert P.paper_value(paper, P.Result("bc", "Pendulum-v1", 5, None)) == "not in the paper's released curves"


def test_without_the_papers_file_the_page_says_so(tmp_path):
    tree = _tree(tmp_path, [_record(0, [100.0, 300.0])], paper=False)
    table, png = P.page_parts(tree)
    assert P.load_paper(tree) is None and "| paper values unavailable |" in table
    assert png.startswith(b"\x89PNG")
    assert P.results_table([], None) == "*No run records yet.*"


def test_the_committed_tree_reads_and_the_page_marks_its_markers():
    records = read_records(RESULTS)
    assert VALUEDICE in [r["run_id"] for r in records]
    text = (DOCS / "results.md").read_text(encoding="utf-8")
    assert "<!-- results-table -->" in text and "<!-- results-figure -->" in text
    assert "‡ (*record lost*)" in text
    table = P.results_table(records, P.load_paper(RESULTS))
    assert sum(line.startswith("| valuedice, HalfCheetah, 5 trajectories") for line in table.splitlines()) == 1


def test_the_papers_values_are_a_copy_of_the_shared_file():
    shared = ROOT.parent / "shared" / "paper" / "paper_curves.json"
    if not shared.is_file():
        pytest.skip("the shared paper folder is not beside this checkout")
    assert json.loads((RESULTS / P.PAPER_FILE).read_text()) == json.loads(shared.read_text())


def test_the_tabular_page_shows_the_bounds_figure_with_its_command():
    text = (DOCS / "tabular.md").read_text(encoding="utf-8")
    assert "`moma bounds --out docs/img/bounds`" in text and "(img/bounds/bounds.png)" in text
    assert (DOCS / "img" / "bounds" / "bounds.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.slow
def test_the_committed_bounds_output_is_what_moma_bounds_writes(tmp_path):
    from moma.tabular.bounds import default_Ts, format_table, run_bounds

    result = run_bounds(Ts=default_Ts(5, 200, 8), eps=[0.001, 0.002], H=2, tolerance=0.15)
    committed = (DOCS / "img" / "bounds" / "bounds.md").read_text(encoding="utf-8")
    assert format_table(result) in committed
