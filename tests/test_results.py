"""record.json: each finished run's record, written by its folder's owner, read back bounded and
checked; ``moma results add`` gathers records into a results tree."""

from __future__ import annotations

import copy
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import moma
from moma.errors import ConfigError, DataError
from moma.experiments import Store
from moma.experiments.jobs import execute_job, make_job
from moma.logging import read_jsonl
from moma.results import add_records, default_results_dir, read_records
from moma.training import record as R
from moma.training.record import MAX_BYTES, read_record, write_record

from .experiments.helpers import toy_spec


@pytest.fixture(scope="module")
def bc_run(tmp_path_factory):
    """A finished moma.train run of BC, from Python: (learner, result, run folder)."""
    from moma.envs import make_env
    from moma.experts.base import CallableExpert

    env = make_env("Pendulum-v1")
    expert = CallableExpert(lambda obs: np.clip(-8 * np.arctan2(obs[:, 1], obs[:, 0]) - 1.5 * obs[:, 2], -2, 2)[:, None],
                            env.observation_space, env.action_space)
    demos = moma.collect_demos(expert, "Pendulum-v1", n_trajectories=3, seed=0)
    learner = moma.BC("Pendulum-v1", demos=demos, config=moma.BC.Config(steps=40, hidden=(8, 8), eval_episodes=2, log_every=10),
                      seed=4)
    run_dir = tmp_path_factory.mktemp("bc") / "run"
    result = moma.train(learner, 40, run_dir, eval_every=20, verbose=False)
    return learner, result, run_dir


def test_a_finished_python_run_writes_its_record(bc_run):
    import torch

    from moma.threads import thread_settings

    learner, result, run_dir = bc_run
    record = json.loads((run_dir / "record.json").read_text())
    assert (record["format"], record["version"]) == ("moma.run-record", 1)
    assert (record["algorithm"], record["env"], record["seed"]) == ("bc", "Pendulum-v1", 4)
    assert (record["n_trajectories"], record["n_steps"], record["data"]) == (3, learner.demos.n_steps, None)
    assert record["budget"] == {"steps": 40, "unit": "updates"}
    assert record["schedule"]["eval_every"] == 20 and record["spec"] is None
    assert record["config"] == json.loads((run_dir / "config.json").read_text())["config"]
    assert record["config"]["hidden"] == [8, 8] and record["config"]["eval_episodes"] == 2
    assert record["evals"] == read_jsonl(run_dir / "evals.jsonl") == result.evals
    assert [(p["step"], len(p["returns"])) for p in record["evals"]] == [(20, 2), (40, 2)]
    assert record["final"] == result.metrics and record["final"]["final_return"] == result.evals[-1]["mean"]
    assert record["versions"]["torch"] == torch.__version__
    assert set(record["versions"]) == {"python", "torch", "gymnasium", "stable_baselines3", "numpy"}
    assert record["machine"]["threads"] == thread_settings() and record["machine"]["cpu"]
    assert record["moma"]["version"] == moma.__version__
    assert 0 < record["wall_s"] < 600 and record["started"] < record["finished"] and record["resumed"] is False
    assert record["run_id"].startswith("bc-Pendulum-v1-n3-s4-")
    assert read_record(run_dir) == read_record(run_dir / "record.json") == record
    assert not (run_dir / "checkpoint.pt").exists()


def test_the_record_names_the_commit_in_a_checkout_and_none_elsewhere(monkeypatch):
    root = R.checkout_root()
    R.moma_source.cache_clear()
    try:
        if root is not None:
            head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
            assert R.moma_source()["commit"] == head and isinstance(R.moma_source()["source_modified"], bool)
        R.moma_source.cache_clear()
        monkeypatch.setattr(R, "checkout_root", lambda: None)  # installed, not a checkout
        assert R.moma_source() == {"version": moma.__version__, "commit": None, "source_modified": None}
        R.moma_source.cache_clear()
        monkeypatch.setattr(R, "checkout_root", lambda: Path("/"))

        def no_git(*args, **kwargs):
            raise FileNotFoundError("git")

        monkeypatch.setattr(R.subprocess, "run", no_git)  # a checkout, but no git installed
        assert R.moma_source()["commit"] is None
    finally:
        R.moma_source.cache_clear()


def test_a_runner_run_writes_its_record_with_its_spec(tmp_path):
    store = Store(tmp_path / "store")
    spec = toy_spec(seed=2)
    outcome = execute_job(make_job(spec, store, capture=False))
    run_dir = store.run_dir(spec.run_id)
    record = read_record(run_dir)
    assert (record["run_id"], record["algorithm"], record["env"], record["seed"]) == (spec.run_id, "toy", "toy-env", 2)
    assert record["spec"] == spec.to_dict() and record["n_trajectories"] == 4 and record["budget"] is None
    assert record["final"] == outcome["metrics"] == json.loads((run_dir / "final.json").read_text())["metrics"]
    assert record["config"]["steps"] == 60 and [p["step"] for p in record["evals"]] == [20, 40, 60]


def test_a_resumed_run_records_the_numbers_and_the_clock_of_an_uninterrupted_one(tmp_path):
    straight, flaky = toy_spec(seed=7), toy_spec(seed=7, fail_once_at_step=50)
    execute_job(make_job(straight, Store(tmp_path / "a"), capture=False))
    store = Store(tmp_path / "b")
    assert execute_job(make_job(flaky, store, capture=False))["state"] == "failed"
    assert not (store.run_dir(flaky.run_id) / "record.json").exists()  # not finished: no record
    assert execute_job(make_job(flaky, store, capture=False))["state"] == "complete"
    a, b = read_record(Store(tmp_path / "a").run_dir(straight.run_id)), read_record(store.run_dir(flaky.run_id))
    assert a["evals"] == b["evals"] and a["final"] == b["final"]
    assert (a["resumed"], b["resumed"]) == (False, True)
    assert b["wall_s"] > 0 and b["started"] < b["finished"]


def test_the_record_clock_goes_on_from_the_checkpoint(tmp_path):
    from moma.training.run import RunFolder

    folder = RunFolder.open(tmp_path / "run")
    folder._t0 -= 100.0  # as if it had trained 100 s
    folder.save_checkpoint({"step": 1})
    started = folder._started
    folder.close()
    folder = RunFolder.open(tmp_path / "run")
    folder.describe_run(algorithm="x", env="e", seed=0)
    record = folder.finish({"final_return": 1.0, "nan": float("nan")})
    folder.close()
    assert record["wall_s"] >= 100.0 and record["started"] == started and record["resumed"] is True
    assert record["final"] == {"final_return": 1.0, "nan": None}  # JSON has no NaN: null
    assert json.loads((tmp_path / "run" / "record.json").read_text()) == record


# -- reading records back ------------------------------------------------------------------------


@pytest.fixture
def good(bc_run) -> dict:
    return json.loads((bc_run[2] / "record.json").read_text())


@pytest.mark.parametrize("damage, said", [
    (lambda r: [r], "holds a JSON list, not an object"),
    (lambda r: {**r, "version": 2}, "format 'moma.run-record' version 2"),
    (lambda r: {k: v for k, v in r.items() if k != "evals"}, "field 'evals' is missing"),
    (lambda r: {**r, "seed": "4"}, "field 'seed' is a str, expected an integer"),
    (lambda r: {**r, "seed": True}, "field 'seed' is a bool, expected an integer"),
    (lambda r: {**r, "run_id": "../../etc/x"}, "run_id '../../etc/x' is not a run id"),
    (lambda r: {**r, "evals": [{"step": 1, "returns": ["a"]}]}, r"evals\[0\].returns is not a non-empty list of finite numbers"),
    (lambda r: {**r, "final": {"final_return": "high"}}, "final.final_return is a str, expected a number or null"),
])
def test_a_record_that_is_not_moma_s_is_refused_naming_the_file_and_field(tmp_path, good, damage, said):
    path = tmp_path / "record.json"
    path.write_text(json.dumps(damage(copy.deepcopy(good))))
    with pytest.raises(DataError, match=rf"^{path}: {said}.*; not a moma.run-record 1 that moma wrote"):
        read_record(path)


def test_a_truncated_oversized_or_odd_record_file_is_refused(tmp_path, good):
    path = tmp_path / "record.json"
    text = json.dumps(good)
    path.write_text(text[: len(text) // 2])
    with pytest.raises(DataError, match=rf"^{path}: truncated or corrupt, not a run record"):
        read_record(path)
    path.write_text(text)
    with pytest.raises(DataError, match=rf"^{path}: more than 100 bytes"):
        read_record(path, max_bytes=100)
    big = tmp_path / "big.json"
    with open(big, "wb") as handle:  # a bomb of a record: refused after MAX_BYTES, not read whole
        handle.truncate(MAX_BYTES + 10)
    with pytest.raises(DataError, match="more than 4194304 bytes"):
        read_record(big)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(DataError, match="is a FIFO"):
        read_record(fifo)
    with pytest.raises(DataError, match="no such run record"):
        read_record(tmp_path / "nothing")
    with pytest.raises(DataError, match="field 'seed'"):
        write_record(tmp_path / "out.json", {**good, "seed": -1.5})  # written only as it reads back
    assert not (tmp_path / "out.json").exists()


# -- the results tree ------------------------------------------------------------------------------


def test_add_records_copies_a_store_s_finished_runs_once(tmp_path, bc_run):
    store = Store(tmp_path / "store")
    done = [toy_spec(seed=s) for s in (0, 1)]
    failed = toy_spec(seed=2, fail_at_step=30)
    for spec in (*done, failed):
        execute_job(make_job(spec, store, capture=False))
    out = tmp_path / "results"
    added = add_records([store.root, bc_run[2]], out)
    python_id = read_record(bc_run[2])["run_id"]
    assert sorted(added.added) == sorted([s.run_id for s in done] + [python_id])
    assert added.without_record == [store.run_dir(failed.run_id)]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{r}.json" for r in added.added)
    for spec in done:
        assert read_record(out / f"{spec.run_id}.json") == read_record(store.run_dir(spec.run_id))
    assert [r["run_id"] for r in read_records(out)] == sorted(added.added)
    again = add_records([store.root], out)
    assert again.added == [] and sorted(again.unchanged) == sorted(s.run_id for s in done)
    # run again (overwritten): its new record replaces the old
    execute_job(make_job(done[0], store, capture=False, overwrite=True))
    assert add_records([store.run_dir(done[0].run_id)], out).replaced == [done[0].run_id]


def test_add_records_copies_nothing_when_one_record_is_damaged(tmp_path):
    store = Store(tmp_path / "store")
    specs = [toy_spec(seed=s) for s in (0, 1)]
    for spec in specs:
        execute_job(make_job(spec, store, capture=False))
    damaged = store.run_dir(specs[1].run_id) / "record.json"
    damaged.write_text("[]")
    with pytest.raises(DataError, match=rf"^{damaged}: holds a JSON list"):
        add_records([store.root], tmp_path / "results")
    assert not (tmp_path / "results").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="holds no run records"):
        add_records([tmp_path / "empty"], tmp_path / "r")
    with pytest.raises(ConfigError, match="no such store, run folder or record"):
        add_records([tmp_path / "missing"], tmp_path / "r")


def test_moma_results_add_from_the_shell(tmp_path, capsys):
    from moma.cli import main

    store = Store(tmp_path / "store")
    spec = toy_spec(seed=3)
    execute_job(make_job(spec, store, capture=False))
    assert main(["results", "add", str(store.root), "--out", str(tmp_path / "results")]) == 0
    out = capsys.readouterr().out
    assert f"{tmp_path / 'results'}: 1 records added, 0 replaced, 0 unchanged" in out and f"{spec.run_id}.json" in out
    assert (tmp_path / "results" / f"{spec.run_id}.json").is_file()
    assert main(["results", "add", str(tmp_path / "missing")]) == 1
    assert "no such store, run folder or record" in capsys.readouterr().err


def test_the_default_results_tree_is_the_checkout_s(monkeypatch, tmp_path):
    root = R.checkout_root()
    if root is not None:
        assert default_results_dir() == root / "results"
    monkeypatch.setattr("moma.results.checkout_root", lambda: None)
    monkeypatch.chdir(tmp_path)
    assert default_results_dir() == tmp_path / "results"
