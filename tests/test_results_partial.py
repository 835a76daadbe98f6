"""Partial records: ``snapshot_record`` and ``moma results add --partial --commit`` keep a run
that has no record.json (still going, stopped, or from before records) in the results tree."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from moma.errors import ConfigError, DataError
from moma.results import add_records, read_records, snapshot_record
from moma.training.record import check_record, read_record, write_record

COMMIT = "a08dc8c2e2b13b6c86f259f92aa001a42a14419b"
RUN_ID = "valuedice-HalfCheetahBulletEnv-v0-n5-s0-1b1fe32c"


def _lines(path: Path, rows) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def make_run(parent: Path, *, checkpoint: bool = True, n_evals: int = 2) -> Path:
    """A runner's run folder of an unfinished run, as an older moma left it: no record.json."""
    run = parent / "runs" / RUN_ID
    run.mkdir(parents=True)
    spec = {"algorithm": "valuedice", "env": "HalfCheetahBulletEnv-v0", "n_trajectories": 5, "seed": 0,
            "data": "demos.npz", "overrides": {"eval_every": 25000}, "trusted": True}
    config = {"steps": 500000, "eval_every": 25000, "batch_size": 256}
    (run / "config.json").write_text(json.dumps({"config": config, "spec": spec,
                                                 "threads": {"threads": 1, "cores": 2}}))
    (run / "spec.json").write_text(json.dumps(spec))
    (run / "status.json").write_text(json.dumps({"state": "running", "started": "2026-01-01T00:00:00.000+00:00",
                                                 "resumed": False, "starts": 1}))
    evals = [{"step": 25000, "returns": [1.0, 3.0], "mean": 2.0, "std": 1.0, "se": 0.7071, "n": 2},
             {"step": 50000, "returns": [-4.0, 0.0], "mean": -2.0, "std": 2.0, "se": 1.4142, "n": 2}][:n_evals]
    _lines(run / "evals.jsonl", evals)
    _lines(run / "metrics.jsonl", [{"step": 500, "time": 10.0}, {"step": 25000, "time": 600.5},
                                   {"step": 50000, "time": 1200.25}, {"step": 50500, "time": 1212.0}])
    if checkpoint:
        (run / "checkpoint.pt").write_bytes(b"not read")
    return run


def test_a_snapshot_records_the_run_as_it_stands(tmp_path):
    run = make_run(tmp_path)
    record = snapshot_record(run, commit=COMMIT.upper())
    assert record["partial"] is True
    assert record["snapshot"] == {"checkpoint": True, "state": "running", "last_step": 50000}
    assert (record["run_id"], record["algorithm"], record["env"], record["seed"], record["n_trajectories"]) == (
        RUN_ID, "valuedice", "HalfCheetahBulletEnv-v0", 0, 5)
    assert record["budget"] == {"steps": 500000, "unit": "updates"}  # ValueDICE counts updates
    assert record["moma"] == {"version": None, "commit": COMMIT, "source_modified": None}
    assert record["config"]["batch_size"] == 256 and record["spec"]["overrides"] == {"eval_every": 25000}
    assert [p["step"] for p in record["evals"]] == [25000, 50000]
    # the last evaluation's numbers, the best so far; the metrics' time at the last evaluation
    assert record["final"] == {"final_return": -2.0, "final_return_se": 1.4142, "best_return": 2.0, "steps": 50000.0}
    assert record["wall_s"] == 1200.25
    assert record["machine"]["threads"] == {"threads": 1, "cores": 2}
    assert record["started"] == "2026-01-01T00:00:00.000+00:00" and record["resumed"] is False
    check_record(record, run)
    # taken again with nothing new: the same record
    assert snapshot_record(run, commit=COMMIT) == record


def test_a_snapshot_says_whether_the_run_can_go_on(tmp_path):
    record = snapshot_record(make_run(tmp_path, checkpoint=False, n_evals=0))
    assert record["snapshot"] == {"checkpoint": False, "state": "running", "last_step": None}
    assert record["evals"] == [] and record["final"] == {} and record["wall_s"] == 0.0
    assert record["moma"]["commit"] is None


def test_a_snapshot_refuses_what_it_cannot_record(tmp_path):
    run = make_run(tmp_path)
    with pytest.raises(ConfigError, match="not a git commit hash"):
        snapshot_record(run, commit="HEAD~1")
    (run / "config.json").write_text("{cut")
    with pytest.raises(DataError, match="config.json: not JSON"):
        snapshot_record(run)
    (run / "config.json").unlink()
    with pytest.raises(ConfigError, match="no config.json"):
        snapshot_record(run)
    (run / "record.json").write_text("{}")
    with pytest.raises(ConfigError, match="holds a record.json"):
        snapshot_record(run)


def test_add_partial_keeps_the_run_and_never_covers_a_finished_record(tmp_path):
    store = tmp_path / "store"
    run = make_run(store)
    out = tmp_path / "results"
    left = add_records([store], out)
    assert left.added == [] and left.without_record == [run] and "--partial" in left.describe()
    with pytest.raises(ConfigError, match="give --partial too"):
        add_records([store], out, commit=COMMIT)
    first = add_records([store], out, partial=True, commit=COMMIT)
    assert first.added == [RUN_ID] and first.partial == [RUN_ID] and "1 of them partial" in first.describe()
    assert read_records(out)[0]["partial"] is True
    assert add_records([store], out, partial=True, commit=COMMIT).unchanged == [RUN_ID]
    # one more evaluation: the partial record grows
    with open(run / "evals.jsonl", "a") as handle:
        handle.write(json.dumps({"step": 75000, "returns": [5.0], "mean": 5.0, "std": 0.0, "se": 0.0, "n": 1}) + "\n")
    grown = add_records([store], out, partial=True, commit=COMMIT)
    assert grown.replaced == [RUN_ID] and read_record(out / f"{RUN_ID}.json")["final"]["best_return"] == 5.0
    # the finished run's record replaces the partial one, and a later snapshot leaves it alone
    finished = {k: v for k, v in read_record(out / f"{RUN_ID}.json").items() if k not in ("partial", "snapshot")}
    finished["final"] = {"final_return": 7.0}
    write_record(out / f"{RUN_ID}.json", finished)
    kept = add_records([store], out, partial=True, commit=COMMIT)
    assert kept.kept_finished == [RUN_ID] and kept.replaced == [] and "not written over" in kept.describe()
    assert read_record(out / f"{RUN_ID}.json")["final"] == {"final_return": 7.0}


def test_check_record_reads_partial_fields_and_refuses_bad_ones(tmp_path):
    record = snapshot_record(make_run(tmp_path), commit=COMMIT)
    finished = {k: v for k, v in record.items() if k not in ("partial", "snapshot")}
    check_record(finished, "r.json")  # a version-1 record without them: a finished run's
    check_record({**finished, "partial": False}, "r.json")
    for bad, message in [({"partial": "yes"}, "'partial' is a str"),
                         ({"snapshot": None}, "needs 'snapshot'"),
                         ({"snapshot": {"checkpoint": 1}}, "needs 'snapshot'"),
                         ({"snapshot": {"checkpoint": True, "last_step": 2.5}}, "last_step is a float"),
                         ({"snapshot": {"checkpoint": True, "state": 3}}, "state is a int")]:
        with pytest.raises(DataError, match=message):
            check_record({**record, **bad}, "r.json")
    with pytest.raises(DataError, match="belongs to a partial record"):
        check_record({**finished, "snapshot": record["snapshot"]}, "r.json")


def test_the_cli_adds_a_partial_record_with_its_commit(tmp_path):
    store = tmp_path / "store"
    make_run(store)
    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "moma.cli", "results", "add", "--partial", "--commit", COMMIT, str(store), "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=os.environ)
    assert done.returncode == 0, done.stderr
    assert "1 records added" in done.stdout and f"{RUN_ID}.json" in done.stdout
    assert read_record(out / f"{RUN_ID}.json")["moma"]["commit"] == COMMIT


def test_a_snapshot_of_a_stopped_or_finished_run_says_which(tmp_path):
    import socket

    from moma.results_page import _seed_cell

    run = make_run(tmp_path / "a")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    status = json.loads((run / "status.json").read_text())
    (run / "status.json").write_text(json.dumps({**status, "host": socket.gethostname(), "pid": dead.pid}))
    stopped = snapshot_record(run)
    assert stopped["snapshot"]["state"] == "interrupted"  # its process is gone: it goes on only when started again
    assert _seed_cell(stopped) == "s0: -2.0 (at 50k of 500k; partial, interrupted)"
    # a runner's run that finished under a moma from before records: final.json has its metrics
    done = make_run(tmp_path / "b", checkpoint=False)
    (done / "status.json").write_text(json.dumps({**status, "state": "complete"}))
    (done / "final.json").write_text(json.dumps({"run_id": RUN_ID, "metrics": {"final_return": -2.0, "steps": 50000.0},
                                                 "duration_s": 1300.0}))
    record = snapshot_record(done)
    assert record["final"] == {"final_return": -2.0, "steps": 50000.0}
    assert record["snapshot"] == {"checkpoint": False, "state": "complete", "last_step": 50000}
    assert _seed_cell(record) == "s0: -2.0 (at 50k of 500k; partial, finished before records)"
