"""The library's face: every algorithm is trained by the same ten lines, and continues exactly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import moma
from moma.errors import ConfigError

OFFLINE = dict(steps=200, log_every=100, eval_episodes=2, checkpoint_every=100, progress=False)
SAC = dict(total_timesteps=300, eval_freq=150, eval_episodes=2, train_freq=8, gradient_steps=4, batch_size=32,
           buffer_size=5_000, learning_starts=50)


@pytest.fixture(scope="module")
def pendulum_demos():
    from moma.envs import make_env
    from moma.experts.base import CallableExpert

    env = make_env("Pendulum-v1")
    expert = CallableExpert(lambda obs: np.clip(-8 * np.arctan2(obs[:, 1], obs[:, 0]) - 1.5 * obs[:, 2], -2, 2)[:, None],
                            env.observation_space, env.action_space)
    return moma.collect_demos(expert, "Pendulum-v1", n_trajs=2, seed=0)


CASES = {
    "BC": ("Pendulum-v1", "demos", OFFLINE, 200),
    "ValueDICE": ("Pendulum-v1", "demos", dict(OFFLINE, batch_size=32), 200),
    "AdVIL": ("Pendulum-v1", "demos", dict(OFFLINE, batch_size=32), 200),
    "GAIL": ("Pendulum-v1", "demos", dict(total_timesteps=256, n_envs=1, n_steps=128, eval_freq=128, eval_episodes=1), 256),
    "SQIL": ("Pendulum-v1", "demos", SAC, 300),
    "AdRIL": ("Pendulum-v1", "demos", dict(SAC, f_update_freq=100, restart_every=100), 300),
    "DAgger": ("CartPole-v1", "expert", dict(rounds=2, trajs_per_round=1, steps=50, eval_episodes=1), 2),
    "DAeQuIL": ("CartPole-v1", "expert", dict(rounds=2, trajs_per_round=1, pi_steps=30, f_steps=20, eval_episodes=1), 2),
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
