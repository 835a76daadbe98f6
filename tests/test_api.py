"""The library's face: every algorithm is trained by the same ten lines, and continues exactly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import moma
from moma.errors import ConfigError

OFFLINE = dict(steps=200, log_every=100, eval_episodes=2, checkpoint_every=100, progress=False)
SAC = dict(steps=300, eval_every=150, eval_episodes=2, train_freq=8, gradient_steps=4, batch_size=32,
           buffer_size=5_000, learning_starts=50)


CASES = {
    "BC": ("Pendulum-v1", "demos", OFFLINE, 200),
    "ValueDICE": ("Pendulum-v1", "demos", dict(OFFLINE, batch_size=32), 200),
    "AdVIL": ("Pendulum-v1", "demos", dict(OFFLINE, batch_size=32), 200),
    "GAIL": ("Pendulum-v1", "demos", dict(steps=256, n_envs=1, n_steps=128, eval_every=128, eval_episodes=1), 256),
    "SQIL": ("Pendulum-v1", "demos", SAC, 300),
    "AdRIL": ("Pendulum-v1", "demos", dict(SAC, f_update_every=100, restart_every=100), 300),
    "DAgger": ("CartPole-v1", "expert", dict(rounds=2, trajs_per_round=1, updates_per_round=50, eval_episodes=1), 2),
    "DAeQuIL": ("CartPole-v1", "expert", dict(rounds=2, trajs_per_round=1, updates_per_round=30, f_updates_per_round=20, eval_episodes=1), 2),
}


@pytest.mark.parametrize("name", list(CASES))
def test_every_algorithm_by_the_same_lines(name, pendulum_demos, cartpole_expert_dir, tmp_path):
    torch.set_num_threads(1)
    env, needs, settings, n = CASES[name]
    cls = getattr(moma, name)
    inputs = {"demos": pendulum_demos} if needs == "demos" else {"expert": moma.load_expert(cartpole_expert_dir, env)}
    # -- the user's script ---------------------------------------------------------------------
    learner = cls(env, **inputs, config=cls.Config(**settings), seed=0)
    learner.learn(n)
    result = moma.evaluate(learner.policy, env, n_episodes=2)
    learner.save(tmp_path / "learner.zip")
    again = cls.load(tmp_path / "learner.zip", **({"expert": inputs["expert"]} if needs == "expert" else {}))
    # ------------------------------------------------------------------------------------------
    assert np.isfinite(result.mean) and result.n == 2
    assert learner.step >= n and again.step == learner.step
    obs = np.stack([moma.make_env(env).reset(seed=s)[0] for s in range(3)])
    action, _ = learner.policy.predict(obs, deterministic=True)  # SB3's predict
    assert np.array_equal(action, again.policy.predict(obs, deterministic=True)[0])
    again.learn(1)  # continues
    assert again.step > learner.step
    if needs == "expert":  # an expert object is not saved: loading without it is refused
        with pytest.raises(ConfigError, match="give it again"):
            cls.load(tmp_path / "learner.zip")


@pytest.mark.parametrize("name", ["BC", "AdVIL", "ValueDICE"])
def test_offline_learn_in_pieces_and_through_a_save_equals_one_call(name, pendulum_demos, tmp_path):
    cls = getattr(moma, name)
    cfg = cls.Config(**dict(OFFLINE, batch_size=32))
    one = cls("Pendulum-v1", demos=pendulum_demos, config=cfg, seed=3).learn(250)
    first = cls("Pendulum-v1", demos=pendulum_demos, config=cfg, seed=3).learn(130)
    first.save(tmp_path / "half.zip")
    rest = cls.load(tmp_path / "half.zip").learn(70).learn(50)
    for a, b in zip(one.policy.state_dict().values(), rest.policy.state_dict().values()):
        assert torch.equal(a, b)


def test_train_in_a_folder_resumes_to_the_same_numbers(pendulum_demos, tmp_path):
    cfg = moma.AdVIL.Config(**dict(OFFLINE, steps=300, eval_every=100, batch_size=32))
    whole = moma.train(moma.AdVIL("Pendulum-v1", demos=pendulum_demos, config=cfg, seed=1), run_dir=tmp_path / "a", verbose=False)

    class Stop(moma.Callback):
        def on_point(self, learner, step, metrics):
            if step == 200:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        moma.train(moma.AdVIL("Pendulum-v1", demos=pendulum_demos, config=cfg, seed=1), run_dir=tmp_path / "b",
                   callbacks=[Stop()], verbose=False)
    assert (tmp_path / "b" / "checkpoint.pt").exists()
    resumed = moma.train(moma.AdVIL("Pendulum-v1", demos=pendulum_demos, config=cfg, seed=1), run_dir=tmp_path / "b", verbose=False)
    assert [e["returns"] for e in resumed.evals] == [e["returns"] for e in whole.evals]
    assert (tmp_path / "b" / "policy.zip").exists() and not (tmp_path / "b" / "checkpoint.pt").exists()


def test_train_in_a_folder_writes_its_config(pendulum_demos, tmp_path):
    import json

    cfg = moma.BC.Config(**OFFLINE)
    moma.train(moma.BC("Pendulum-v1", demos=pendulum_demos, config=cfg, seed=0), run_dir=tmp_path, verbose=False)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["config"]["steps"] == 200 and saved["learner"] == "bc" and saved["seed"] == 0
    assert moma.load_policy(tmp_path / "policy.zip").act(np.zeros(3)).shape == (1,)


def test_bad_input_is_refused_in_one_line(pendulum_demos):
    with pytest.raises(ConfigError, match="steps must be at least 1"):
        moma.BC.Config(steps=-5)
    with pytest.raises(ConfigError, match="demonstrations"):
        moma.BC("Pendulum-v1")
    with pytest.raises(ConfigError, match="batch_size: expected an integer"):
        moma.BC.config_for("Pendulum-v1", batch_size="big")
    with pytest.raises(ConfigError, match="n must be a non-negative integer"):
        moma.BC("Pendulum-v1", demos=pendulum_demos, config=moma.BC.Config(progress=False)).learn(-1)
    with pytest.raises(ConfigError, match="no policy before the first round"):
        moma.DAgger("CartPole-v1", expert=lambda obs: np.zeros(len(obs), dtype=int)).policy


# -- points are the only way out -----------------------------------------------------------------


class Recorder(moma.Callback):
    """Every point's metrics as a metrics.jsonl row would hold them (keys under train/, NaN as null)."""

    def __init__(self):
        self.rows = []

    def on_point(self, learner, step, metrics):
        if metrics:
            self.rows.append({"step": step, **{k if "/" in k else f"train/{k}": (None if v != v else float(v))
                                               for k, v in metrics.items()}})


def _learning_rows(rows):
    """Rows without the eval/ rows of moma.train and without the time/ keys and column."""
    return [{k: v for k, v in r.items() if k != "time" and not k.startswith("time/")} for r in rows
            if not any(k.startswith("eval/") for k in r)]


def _inputs(name, pendulum_demos, cartpole_expert_dir):
    env, needs, settings, _ = CASES[name]
    inputs = {"demos": pendulum_demos} if needs == "demos" else {"expert": moma.load_expert(cartpole_expert_dir, env)}
    return env, inputs, getattr(moma, name).Config(**settings)


@pytest.mark.parametrize("name", ["BC", "AdVIL", "ValueDICE", "DAgger", "DAeQuIL"])
def test_plain_learn_sees_the_rows_that_train_writes(name, pendulum_demos, cartpole_expert_dir, tmp_path):
    from moma.logging import read_metrics

    torch.set_num_threads(1)
    env, inputs, cfg = _inputs(name, pendulum_demos, cartpole_expert_dir)
    cls = getattr(moma, name)
    recorder = Recorder()
    plain = cls(env, **inputs, config=cfg, seed=0)
    plain.learn(plain.schedule().total, callbacks=[recorder])
    loggers = []  # the driver subscribes to the points; it hands the learner no logger

    class Watch(moma.Callback):
        def on_point(self, learner, step, metrics):
            loggers.append(getattr(learner, "logger", None))

    moma.train(cls(env, **inputs, config=cfg, seed=0), run_dir=tmp_path, verbose=False, callbacks=[Watch()])
    assert loggers and not any(loggers)
    written = read_metrics(tmp_path)
    assert any(k.startswith("eval/") for r in written for k in r)  # train's evaluations are rows of their own
    assert len(recorder.rows) == 2  # two chunks of 100 updates, or two rounds
    assert _learning_rows(recorder.rows) == _learning_rows(written)
    if name in ("DAgger", "DAeQuIL"):  # a round's timings are time/ keys, the rest is learning
        assert {"time/rollout_s", "time/update_s", "train/rollout_return"} <= recorder.rows[0].keys()


def test_the_writers_give_json_lines_and_tensorboard_from_plain_learn(pendulum_demos, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from moma.logging import read_metrics

    recorder = Recorder()
    learner = moma.BC("Pendulum-v1", demos=pendulum_demos, config=moma.BC.Config(**OFFLINE), seed=0)
    learner.learn(200, callbacks=[recorder, moma.JSONLinesWriter(tmp_path / "jl"), moma.TensorBoardWriter(tmp_path / "tb")])
    rows = read_metrics(tmp_path / "jl")
    assert [r["step"] for r in rows] == [100, 200] and _learning_rows(rows) == recorder.rows
    assert (tmp_path / "jl" / "metrics.csv").read_text().splitlines()[0] == "step,time,key,value"
    assert not list((tmp_path / "jl").glob("events.out.tfevents.*"))
    assert not (tmp_path / "tb" / "metrics.jsonl").exists()
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("train/loss")] == [
        (r["step"], pytest.approx(r["train/loss"], rel=1e-6)) for r in recorder.rows]
    # one writer across calls appends; a new writer on the folder starts it over, unless told to append
    writer = moma.MetricsWriter(tmp_path / "both")
    learner.learn(100, callbacks=[writer]).learn(100, callbacks=[writer])
    assert [r["step"] for r in read_metrics(tmp_path / "both")] == [300, 400]
    assert list((tmp_path / "both").glob("events.out.tfevents.*"))
    learner.learn(100, callbacks=[moma.JSONLinesWriter(tmp_path / "both", append=True)])
    assert [r["step"] for r in read_metrics(tmp_path / "both")] == [300, 400, 500]
    learner.learn(100, callbacks=[moma.JSONLinesWriter(tmp_path / "both")])
    assert [r["step"] for r in read_metrics(tmp_path / "both")] == [600]
    with pytest.raises(ValueError, match="writes the tables"):
        moma.MetricsWriter(tmp_path, files=False, tensorboard=False)


def test_the_wandb_writer_logs_every_point_offline(pendulum_demos, tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_SILENT", "true")
    recorder = Recorder()
    writer = moma.WandbWriter(project="moma-test", dir=str(tmp_path))
    learner = moma.BC("Pendulum-v1", demos=pendulum_demos, config=moma.BC.Config(**OFFLINE), seed=0)
    learner.learn(200, callbacks=[recorder, writer])
    run = writer.run
    assert run.config["learner"] == "bc" and run.config["steps"] == 200
    assert run.summary["train/loss"] == pytest.approx(recorder.rows[-1]["train/loss"])
    writer.finish()
    assert writer.run is None and list(tmp_path.glob("wandb/offline-run-*/run-*.wandb"))


def test_the_wandb_writer_without_wandb_says_what_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb then fails
    with pytest.raises(ConfigError, match=r'pip install "moma-il\[wandb\]"'):
        moma.WandbWriter(project="x")


# -- a learner's randomness is its own ----------------------------------------------------------------


def _weights(learner):
    return [t.clone() for t in learner.policy.state_dict().values()]


@pytest.mark.parametrize("name", ["BC", "SQIL", "DAgger"])
def test_building_another_learner_or_drawing_between_construction_and_learn_changes_nothing(
        name, pendulum_demos, cartpole_expert_dir):
    import random

    torch.set_num_threads(1)
    env, inputs, cfg = _inputs(name, pendulum_demos, cartpole_expert_dir)
    cls, n = getattr(moma, name), CASES[name][3]
    undisturbed = _weights(cls(env, **inputs, config=cfg, seed=0).learn(n))
    learner = cls(env, **inputs, config=cfg, seed=0)
    moma.BC("Pendulum-v1", demos=pendulum_demos, config=moma.BC.Config(**OFFLINE), seed=5)  # seeds nothing global now
    np.random.rand(7), torch.rand(7), random.random()
    disturbed = _weights(learner.learn(n))
    assert all(torch.equal(a, b) for a, b in zip(undisturbed, disturbed))


def test_a_learner_leaves_the_callers_generators_as_they_were(pendulum_demos, tmp_path):
    import random

    np.random.seed(11), torch.manual_seed(11), random.seed(11)
    expected = np.random.rand(3), torch.rand(3), random.random()
    np.random.seed(11), torch.manual_seed(11), random.seed(11)
    learner = moma.BC("Pendulum-v1", demos=pendulum_demos, config=moma.BC.Config(**OFFLINE), seed=0)
    learner.learn(100)
    learner.save(tmp_path / "bc.zip")
    moma.BC.load(tmp_path / "bc.zip").state_dict()
    got = np.random.rand(3), torch.rand(3), random.random()
    assert np.array_equal(got[0], expected[0]) and torch.equal(got[1], expected[1]) and got[2] == expected[2]


def test_state_dict_outside_learn_holds_the_learners_generators_not_the_callers(pendulum_demos):
    torch.set_num_threads(1)
    learner = moma.SQIL("Pendulum-v1", demos=pendulum_demos, config=moma.SQIL.Config(**SAC), seed=0).learn(100)
    before = learner.state_dict()
    torch.rand(5), np.random.rand(5)  # the caller's draws
    after = learner.state_dict()
    assert torch.equal(before["model"]["rng"]["torch"], after["model"]["rng"]["torch"])
    assert not torch.equal(after["model"]["rng"]["torch"], torch.get_rng_state())
