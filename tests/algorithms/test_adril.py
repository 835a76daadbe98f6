"""AdRIL end to end: the trainer contract, exact resume, the CLI; learning on Pendulum (slow)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from moma.algorithms import adril
from moma.experiments import RunSpec

from .test_online import TINY, check_resume_is_exact, pendulum_demos, run_algorithm  # noqa: F401


def test_defaults_are_table_10():
    cfg = adril.Config()
    assert (cfg.gamma, cfg.tau, cfg.train_freq, cfg.gradient_steps, cfg.learning_rate) == (0.98, 0.02, 64, 64, 7.3e-4)
    assert cfg.f_update_freq == 1250 and cfg.sampling == "standard" and cfg.lr_schedule == "linear"
    assert cfg.hidden == (256, 256) and cfg.eval_freq == 25_000 and cfg.eval_episodes == 10


def test_train_run_end_to_end(pendulum_demos, tmp_path):
    from moma.policies import load_policy

    spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides={**TINY, "f_update_freq": 100})
    out = run_algorithm(adril, spec, tmp_path)
    assert out["env_steps"] >= 400 and np.isfinite(out["final_return"])
    evals = [json.loads(line) for line in (tmp_path / "evals.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [0, 200, 400]
    pol = load_policy(tmp_path / "policy.zip")
    assert pol.act(np.zeros(3, np.float32)).shape == (1,)
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    keys = set().union(*rows)
    assert {"train/round", "train/reward_expert", "train/actor_loss", "eval/return"} <= keys
    # rounds of 100 steps: by the last evaluation at least 3 rounds have ended
    assert max(r.get("train/round", 0) for r in rows) >= 3


def test_resume_gives_the_same_updates(pendulum_demos, tmp_path):
    spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides={**TINY, "f_update_freq": 100})
    check_resume_is_exact(adril, spec, tmp_path)


def test_unknown_field_and_missing_demos_are_clear(pendulum_demos, tmp_path):
    from moma.errors import ConfigError

    with pytest.raises(ConfigError, match="no field"):
        run_algorithm(adril, RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), overrides={"f_freq": 3}), tmp_path / "a")
    with pytest.raises(ConfigError, match="needs demonstrations"):
        run_algorithm(adril, RunSpec("adril", "Pendulum-v1", overrides=TINY), tmp_path / "b")
    with pytest.raises(ConfigError, match="weighting"):
        run_algorithm(adril, RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), overrides={**TINY, "weighting": "x"}), tmp_path / "c")


def test_cli(pendulum_demos, tmp_path):
    from moma.cli import main

    rc = main(["train", "adril", "--env", "Pendulum-v1", "--demos", str(pendulum_demos), "--n-trajs", "2", "--steps", "200",
               "--eval-every", "100", "--eval-episodes", "1", "--out", str(tmp_path), "--set", "hidden=[16,16]",
               "--set", "learning_starts=50", "--set", "gradient_steps=2", "--sampling", "balanced"])
    assert rc == 0
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir() and p.name.startswith("adril")]
    assert (run / "policy.zip").exists()
    cfg = json.loads((run / "config.json").read_text())["config"]
    assert cfg["sampling"] == "balanced" and cfg["hidden"] == [16, 16]
