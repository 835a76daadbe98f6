"""``moma reproduce`` and ``moma report`` end to end through ``moma.cli.main``."""

from __future__ import annotations

import json

import pytest

from moma.cli import main
from moma.experiments import get_figure

PAPER_FIGURES = ["offline", "online", "adril-sampling", "lunarlander", "forest", "bounds"]


def test_reproduce_runs_resumes_and_reports(tmp_path, capsys):
    out = tmp_path / "toy"
    assert main(["reproduce", "toy", "--executor", "inprocess", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    n = len(get_figure("toy").runs("quick"))
    lines = text.splitlines()
    # The plan and its time estimate come first, then the summary, then the report's path.
    assert lines[0].startswith(f"toy (quick): {n} runs, 0 already complete, {n} to run on 1 worker (inprocess); estimated ")
    assert f"{n} runs completed, 0 already complete, 0 failed" in text
    assert lines[-1] == f"report: {out.resolve()}/report/report.md (and {out.resolve()}/report/index.html)"
    report = (out / "report" / "report.md").read_text()
    assert "| toy-env | fast | 16 |" in report and "87.5" in report
    statuses = [json.loads(p.read_text())["state"] for p in out.glob("runs/*/status.json")]
    assert statuses == ["complete"] * n

    assert main(["reproduce", "toy", "--executor", "inprocess", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"{n} runs, {n} already complete, 0 to run" in text and "nothing to do" in text

    (out / "report" / "report.md").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report" / "report.md").exists() and "report:" in capsys.readouterr().out


def test_a_failed_run_makes_reproduce_exit_1_and_lists_it(tmp_path, capsys, monkeypatch):
    from moma.experiments import RunSpec, registry

    fig = get_figure("toy")
    broken = registry.FigureSpec(
        name="toy-broken", title="t", x_axis="n_trajectories", estimate_s=fig.estimate_s,
        build_runs=lambda scale: [RunSpec("toy", "e", seed=0, overrides={"steps": 20, "fail_at_step": 5})],
    )
    monkeypatch.setitem(registry._FIGURES, "toy-broken", broken)
    code = main(["reproduce", "toy-broken", "--executor", "inprocess", "--out", str(tmp_path), "--no-progress"])
    assert code == 1
    text = capsys.readouterr().out
    assert "1 failed" in text and "toy-e-s0-" in text and "told to fail at step 5" in text


def test_a_figure_whose_trainer_is_missing_fails_in_one_line(tmp_path, capsys, monkeypatch):
    from moma.experiments import RunSpec, registry

    fig = get_figure("toy")
    missing = registry.FigureSpec(
        name="needs-missing", title="t", x_axis="n_trajectories", estimate_s=fig.estimate_s,
        build_runs=lambda scale: [RunSpec("not-written", "e", seed=0)],
    )
    monkeypatch.setitem(registry._FIGURES, "needs-missing", missing)
    monkeypatch.setitem(registry._TRAINERS, "not-written", "moma.algorithms.not_written:train_run")
    out = tmp_path / "never"
    assert main(["reproduce", "needs-missing", "--out", str(out)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("moma: error: TrainerNotAvailable: figure 'needs-missing' needs the trainer")
    assert "moma.algorithms.not_written:train_run" in err[0] and "not written yet" in err[0]
    assert not out.exists()  # nothing written


@pytest.mark.parametrize("figure", PAPER_FIGURES)
def test_every_paper_figure_has_its_trainers(figure):
    from moma.experiments.registry import trainer_available

    assert all(trainer_available(t) for t in get_figure(figure).trainers())


def test_help_lists_every_figure_and_option(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    text = capsys.readouterr().out
    for word in PAPER_FIGURES + ["--scale", "--executor", "--ray-address", "--workers", "--out", "--retries"]:
        assert word in text


def test_report_of_a_folder_that_is_not_a_store(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 1
    assert "is not a results store" in capsys.readouterr().err


def read_demos_run(spec, ctx):
    """A trainer that only reads its spec's demonstrations (for the --trusted test)."""
    from moma.data import load_demos

    return {"n": len(load_demos(spec.data, trusted=spec.trusted))}


def test_reproduce_trusted_reads_a_data_file_that_is_not_the_release(tmp_path, capsys, monkeypatch):
    import numpy as np

    from moma.experiments import RunSpec, registry

    data = tmp_path / "demos.npz"  # the paper's (pickled) format, but not the release's bytes
    np.savez(data, env=np.array("CartPole-v1"), num_trajs=np.array(1),
             **{"0": np.array({"states": np.zeros((3, 4)), "actions": np.zeros(3, dtype=np.int64)}, dtype=object)})
    spec = RunSpec("read-demos", "CartPole-v1", data=str(data), trusted="sha256:" + "0" * 64)
    monkeypatch.setitem(registry._TRAINERS, "read-demos", f"{__name__}:read_demos_run")
    monkeypatch.setitem(registry._FIGURES, "pinned", registry.FigureSpec(
        name="pinned", title="t", x_axis="n_trajectories", y_key="n", estimate_s=lambda spec, scale: 1.0,
        build_runs=lambda scale: [spec]))
    cmd = ["reproduce", "pinned", "--executor", "inprocess", "--out", str(tmp_path / "store"), "--no-progress"]
    assert main(cmd) == 1  # refused, saying why and what to do
    assert "not the paper's released file" in capsys.readouterr().out
    assert main(cmd + ["--trusted"]) == 0
    st = json.loads((tmp_path / "store" / "runs" / spec.run_id / "status.json").read_text())
    assert st["state"] == "complete" and st["starts"] == 2  # the same run (same id), now read
    final = json.loads((tmp_path / "store" / "runs" / spec.run_id / "final.json").read_text())
    assert final["metrics"] == {"n": 1.0}


@pytest.mark.parametrize("flag, value", [("--retries", "-3"), ("--workers", "0"), ("--retries", "two")])
def test_reproduce_refuses_counts_below_their_range(capsys, flag, value):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "toy", flag, value])
    assert exit_info.value.code == 2
    assert f"argument {flag}:" in capsys.readouterr().err


def test_a_local_ray_gets_at_most_one_worker_per_core(capsys, monkeypatch):
    import argparse

    from moma.experiments import cli
    from moma.threads import available_cores

    cores = available_cores()
    args = argparse.Namespace(workers=cores + 6, ray_address=None)
    assert cli._local_ray_workers(args) == cores
    assert f"{cores + 6} Ray workers asked for on {cores} cores: starting Ray with {cores} CPUs" in capsys.readouterr().err
    assert cli._local_ray_workers(argparse.Namespace(workers=cores, ray_address=None)) == cores
    assert cli._local_ray_workers(argparse.Namespace(workers=None, ray_address=None)) is None
    # a cluster's CPUs are the cluster's: --workers is passed as given
    assert cli._local_ray_workers(argparse.Namespace(workers=cores + 6, ray_address="auto")) == cores + 6
    assert capsys.readouterr().err == ""

    seen = {}
    monkeypatch.setattr("moma.experiments.runner.reproduce_figure",
                        lambda *a, **kw: seen.update(kw) or (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        cli._reproduce(argparse.Namespace(figure="toy", scale="quick", executor="ray", out=None, workers=cores + 6,
                                          ray_address=None, retries=0, no_progress=True, trusted=False))
    assert seen["workers"] == cores and seen["retries"] == 0
