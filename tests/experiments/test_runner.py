"""Sweeps skip what is complete, resume from checkpoints, and isolate failures."""

from __future__ import annotations

import io
import json

import pytest
from rich.console import Console

from moma.experiments import RunSpec, Store, run_sweep
from moma.experiments.toy import count_starts
from moma.logging import read_metrics

from .helpers import results, status, toy_spec


def _sweep(specs, store_dir, executor="inprocess", **kw):
    out = io.StringIO()
    summary = run_sweep(specs, store_dir, executor, progress=False, console=Console(file=out), **kw)
    return summary, out.getvalue()


def test_a_run_folder_holds_everything(store_dir):
    spec = toy_spec()
    summary, _ = _sweep([spec], store_dir)
    assert summary.completed == [spec.run_id] and summary.ok
    run_dir = store_dir / "runs" / spec.run_id
    for name in ("spec.json", "config.json", "status.json", "final.json", "evals.jsonl",
                 "metrics.csv", "metrics.jsonl", "policy.pt", "log.txt"):
        assert (run_dir / name).is_file(), name
    assert list(run_dir.glob("events.out.tfevents.*"))
    assert not (run_dir / "checkpoint.pt").exists()  # dropped once complete
    st = status(store_dir, spec.run_id)
    assert st["state"] == "complete" and st["starts"] == 1 and st["pid"] > 0 and st["host"]
    assert st["started"] <= st["finished"] and st["duration_s"] > 0
    config = json.loads((run_dir / "config.json").read_text())
    assert config["config"]["steps"] == 60 and config["config"]["noise"] == 5.0  # resolved defaults
    assert [p["step"] for p in map(json.loads, (run_dir / "evals.jsonl").read_text().splitlines())] == [20, 40, 60]
    steps = [r["step"] for r in read_metrics(run_dir) if "train/loss" in r]
    assert steps == [10, 20, 30, 40, 50, 60]


def test_complete_runs_are_skipped(store_dir):
    specs = [toy_spec(seed=s) for s in range(3)]
    first, _ = _sweep(specs[:2], store_dir)
    assert sorted(first.completed) == sorted(s.run_id for s in specs[:2])
    before = results(store_dir)
    second, _ = _sweep(specs, store_dir)
    assert sorted(second.skipped) == sorted(s.run_id for s in specs[:2])
    assert second.completed == [specs[2].run_id]
    for spec in specs:
        assert count_starts(store_dir / "runs" / spec.run_id) == 1
        assert status(store_dir, spec.run_id)["starts"] == 1
    after = results(store_dir)
    assert all(after[k] == v for k, v in before.items())


def test_failure_is_recorded_and_the_sweep_goes_on(store_dir):
    good = [toy_spec(seed=0), toy_spec(seed=1)]
    bad = toy_spec(seed=2, fail_at_step=30)
    summary, _ = _sweep([good[0], bad, good[1]], store_dir)
    assert sorted(summary.completed) == sorted(s.run_id for s in good)
    assert [run_id for run_id, _ in summary.failed] == [bad.run_id]
    assert "RuntimeError: toy trainer told to fail at step 30" in summary.failed[0][1]
    assert bad.run_id in summary.describe() and "1 failed" in summary.describe()
    st = status(store_dir, bad.run_id)
    assert st["state"] == "failed" and st["error"].startswith("RuntimeError")
    assert "Traceback" in st["traceback"] and "train_run" in st["traceback"]
    assert "told to fail" in (store_dir / "runs" / bad.run_id / "log.txt").read_text()
    assert not summary.ok


def test_an_interrupted_run_resumes_from_its_checkpoint_with_the_same_numbers(tmp_path):
    # The same computation, once straight through and once failing at step 50 (after the
    # checkpoint at 40) on its first start and resumed by the next sweep.
    straight = toy_spec(seed=7)
    flaky = toy_spec(seed=7, fail_once_at_step=50)
    _sweep([straight], tmp_path / "a")
    first, _ = _sweep([flaky], tmp_path / "b")
    assert first.failed and status(tmp_path / "b", flaky.run_id)["state"] == "failed"
    second, _ = _sweep([flaky], tmp_path / "b")
    assert second.completed == [flaky.run_id]
    st = status(tmp_path / "b", flaky.run_id)
    assert st["starts"] == 2 and st["resumed"] is True and st["error"] is None
    (final_a, evals_a), = results(tmp_path / "a").values()
    (final_b, evals_b), = results(tmp_path / "b").values()
    assert final_a == final_b and evals_a == evals_b
    # Steps 50 logged before the failure were cut on resume and logged once again.
    rows_a = read_metrics(tmp_path / "a" / "runs" / straight.run_id)
    rows_b = read_metrics(tmp_path / "b" / "runs" / flaky.run_id)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "time"} for r in rows]  # noqa: E731
    assert strip(rows_a) == strip(rows_b)


def test_a_dying_worker_fails_its_run_only(store_dir):
    specs = [toy_spec(seed=0), toy_spec(seed=1, die_at_step=30), toy_spec(seed=2)]
    summary, _ = _sweep(specs, store_dir, executor="local", workers=2, retries=1)
    assert sorted(summary.completed) == sorted([specs[0].run_id, specs[2].run_id])
    assert [run_id for run_id, _ in summary.failed] == [specs[1].run_id]
    assert "worker process died" in summary.failed[0][1]
    st = status(store_dir, specs[1].run_id)
    assert st["state"] == "failed" and st["starts"] == 2  # tried once more, alone, then given up
    # Whatever the break did to the others, their numbers are those of an in-process sweep.
    _sweep([specs[0], specs[2]], store_dir.parent / "ref")
    ours = results(store_dir)
    assert all(ours[k] == v for k, v in results(store_dir.parent / "ref").items())


def test_the_plan_and_time_estimate_are_printed_before_the_sweep(store_dir):
    specs = [toy_spec(seed=s) for s in range(4)]
    _, out = _sweep(specs[:2], store_dir)
    assert "sweep: 2 runs, 0 already complete, 2 to run on 1 worker (inprocess); estimated 2m 00s" in out
    # The estimate now comes from the runs timed in this store (same trainer, env and overrides).
    _, out = _sweep(specs, store_dir)
    assert "4 runs, 2 already complete, 2 to run" in out
    assert "2 from runs timed in this store" in out
    assert "2m 00s" not in out
    _, out = _sweep(specs, store_dir)
    assert "nothing to do" in out


def test_repeated_runs_are_refused(store_dir):
    from moma.errors import ConfigError

    with pytest.raises(ConfigError):
        _sweep([toy_spec(), toy_spec()], store_dir)


def test_an_unknown_trainer_is_a_clear_error(store_dir):
    from moma.errors import ConfigError

    with pytest.raises(ConfigError, match="no trainer named 'nope'"):
        _sweep([RunSpec("nope", "env")], store_dir)
    assert not Store(store_dir).run_ids()


def test_the_progress_bar_counts_done_and_failed_runs(store_dir):
    out = io.StringIO()
    specs = [toy_spec(seed=0), toy_spec(seed=1, fail_at_step=5)]
    run_sweep(specs, store_dir, "inprocess", console=Console(file=out, width=120))
    text = out.getvalue()
    assert "2/2" in text and "1 done" in text and "1 failed" in text and "ETA" in text


def test_a_run_held_by_another_process_is_left_alone(store_dir):
    import fcntl

    spec = toy_spec()
    run_dir = Store(store_dir).add(spec)
    with open(run_dir.parent / f".{spec.run_id}.lock", "a") as handle:  # as another sweep on the same store would
        fcntl.flock(handle, fcntl.LOCK_EX)
        summary, _ = _sweep([spec], store_dir)
    assert summary.busy == [spec.run_id] and not summary.completed and not summary.ok
    assert status(store_dir, spec.run_id)["state"] == "pending" and count_starts(run_dir) == 0
