import pytest

from moma.cli import main


def test_moma_bounds_end_to_end(tmp_path, capsys):
    code = main(["bounds", "--T-min", "5", "--T-max", "20", "--num-T", "3", "--eps", "0.002",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "| on-Q | UNICYCLE |" in out and "| off-Q | off-Q trap |" in out and "NO" not in out
    assert (tmp_path / "bounds.png").stat().st_size > 1000
    assert "| reward | one-state |" in (tmp_path / "bounds.md").read_text()


def test_moma_bounds_fails_when_slopes_miss_the_tolerance(capsys):
    # with a zero tolerance the finite-T slopes (2.1, not 2) disagree: exit code 1
    assert main(["bounds", "--T-min", "5", "--T-max", "20", "--num-T", "3", "--tolerance", "0"]) == 1


def test_moma_bounds_reports_bad_options_in_one_line(capsys):
    assert main(["bounds", "--T-min", "10", "--T-max", "5"]) == 1
    err = capsys.readouterr().err
    assert "ConfigError" in err and "T_min" in err


def test_every_option_has_help(capsys):
    with pytest.raises(SystemExit):
        main(["bounds", "--help"])
    out = capsys.readouterr().out
    for opt in ("--T-min", "--T-max", "--num-T", "--eps", "--H", "--tolerance", "--out"):
        assert opt in out
    assert out.count("(default") >= 6


def test_bounds_figure_trainer_runs_through_the_experiments_runner(tmp_path):
    from moma.experiments import RunSpec, Store, run_sweep

    specs = [RunSpec("bounds", "UNICYCLE", seed=0, overrides={"moments": m, "horizon": 20})
             for m in ("reward", "off-q", "on-q")]
    run_sweep(specs, tmp_path / "store", executor="inprocess", progress=False, print_plan=False)
    store = Store(tmp_path / "store")
    finals = {s.overrides["moments"]: store.record(s.run_id).final for s in specs}
    # exact numbers: on UNICYCLE off-Q and on-Q lose eps T (T - 1), reward about eps T
    assert finals["on-q"]["gap"] == pytest.approx(0.001 * 20 * 19, rel=1e-6)
    assert finals["off-q"]["gap"] == pytest.approx(0.001 * 20 * 19, rel=1e-6)
    assert finals["reward"]["gap"] < 0.001 * 20 * 1.01
    assert all(f["gap"] <= f["bound"] + 1e-12 for f in finals.values())
