"""AdRIL end to end: the trainer contract, exact resume, the CLI; learning on Pendulum (slow)."""

from __future__ import annotations

from tests.algorithms.rounds import build
import json

import numpy as np
import pytest

from moma.algorithms import adril
from moma.experiments import RunSpec

from .test_online import TINY, check_resume_is_exact, pendulum_demos, run_algorithm  # noqa: F401


def test_defaults_are_table_10():
    cfg = adril.Config()
    assert (cfg.gamma, cfg.tau, cfg.train_freq, cfg.gradient_steps, cfg.lr) == (0.98, 0.02, 64, 64, 7.3e-4)
    assert cfg.f_update_every == 1250 and cfg.sampling == "standard" and cfg.lr_schedule == "linear"
    assert cfg.restart_every == cfg.f_update_every  # the authors' learn() call per round
    assert cfg.hidden == (256, 256) and cfg.eval_every == 25_000 and cfg.eval_episodes == 10


def test_train_run_end_to_end(pendulum_demos, tmp_path):
    from moma.policies import load_policy

    spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides={**TINY, "f_update_every": 100})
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
    spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides={**TINY, "f_update_every": 100})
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

    rc = main(["train", "adril", "--env", "Pendulum-v1", "--demos", str(pendulum_demos), "--n-trajectories", "2", "--steps", "200",
               "--eval-every", "100", "--eval-episodes", "1", "--out", str(tmp_path), "--hidden", "16,16",
               "--learning-starts", "50", "--gradient-steps", "2", "--sampling", "balanced"])
    assert rc == 0
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir() and p.name.startswith("adril")]
    assert (run / "policy.zip").exists()
    cfg = json.loads((run / "config.json").read_text())["config"]
    assert cfg["sampling"] == "balanced" and cfg["hidden"] == [16, 16]


def test_restarting_schedule_by_hand():
    from moma.algorithms.sb3_glue import LinearSchedule

    clock = {"t": 0}
    plain = LinearSchedule(1.0, 400).bind(lambda: clock["t"])
    sawtooth = LinearSchedule(1.0, 400, period=100).bind(lambda: clock["t"])
    # the rate follows the model's steps, whatever SB3's progress_remaining (here always 0.5)
    for t, lr_plain, lr_saw in [(0, 1.0, 1.0), (50, 0.875, 0.5), (99, 0.7525, 0.01), (100, 0.75, 1.0), (150, 0.625, 0.5),
                                (399, 0.0025, 0.01), (400, 0.0, 1.0), (800, 0.0, 1.0)]:
        clock["t"] = t
        assert plain(0.5) == pytest.approx(lr_plain) and sawtooth(0.5) == pytest.approx(lr_saw)
    assert LinearSchedule(2.0, 400)(0.5) == 2.0  # unbound (SB3 building its optimisers): step 0
    with pytest.raises(ValueError, match="horizon"):
        LinearSchedule(1.0, 0)


def test_restarts_warm_up_again_as_repeated_learn_calls_do(pendulum_demos, tmp_path):
    """restart_every=100 with learning_starts=50 and rollouts of 16 steps: the rollouts ending at
    112, 208, 304 and 400 cross a multiple of 100, so SB3 waits 50 steps after each before its next
    update. Updates follow the rollouts ending at 64, 80, 96; 176, 192; 272, 288; 368, 384:
    9 updates of 2 gradient steps (44 without restarts)."""
    import moma
    from moma.experiments.trainers import build_learner

    from .test_online import make_ctx

    for restart_every, n_updates, starts in [(None, 44, 50), (100, 18, 450)]:
        spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2,
                       overrides={**TINY, "f_update_every": 100, "restart_every": restart_every})
        ctx = make_ctx(spec, tmp_path / str(restart_every))
        learner = build_learner(spec, ctx)
        model = learner.model
        try:
            moma.train(learner, folder=ctx, verbose=False)
        finally:
            ctx.logger.close()
        assert model._n_updates == n_updates
        assert model.learning_starts == starts


def test_resume_with_restarts_gives_the_same_updates(pendulum_demos, tmp_path):
    spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2,
                   overrides={**TINY, "f_update_every": 100, "restart_every": 100})
    check_resume_is_exact(adril, spec, tmp_path)


def test_restarting_schedule_follows_env_steps_when_learn_is_called_in_pieces(pendulum_demos):
    """The learning rate restarts every restart_every env steps however learn() is split."""
    import moma
    from moma.data import load_demos

    cfg = adril.Config(**{**TINY, "steps": 500_000, "f_update_every": 100, "restart_every": 100})
    learner = moma.AdRIL("Pendulum-v1", demos=load_demos(pendulum_demos).first(2), config=cfg, seed=0)
    for _ in range(3):
        learner.learn(64)
        t = learner.step
        expected = cfg.lr * (1 - (t % 100) / 100)
        assert learner.model.lr_schedule(learner.model._current_progress_remaining) == pytest.approx(expected)


def test_bullet_presets_sample_as_c3_says_and_weigh_as_the_authors_code():
    from moma import AdRIL

    assert AdRIL.config_for("AntBulletEnv-v0").sampling == "balanced"
    assert AdRIL.config_for("HalfCheetahBulletEnv-v0").sampling == "standard"
    assert AdRIL.config_for("AntBulletEnv-v0", sampling="standard").sampling == "standard"  # overrides win
    for env in ("HalfCheetahBulletEnv-v0", "AntBulletEnv-v0"):
        assert AdRIL.config_for(env).weighting == "authors"
    assert AdRIL.config_for("Pendulum-v1").weighting == "count"  # equation (5) elsewhere
    assert AdRIL.config_for("HalfCheetahBulletEnv-v0", weighting="count").weighting == "count"
