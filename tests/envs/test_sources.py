"""What env= accepts: an id (with kwargs), a gymnasium.Env instance or a factory, in every path."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import moma
from moma.envs import EnvSource, as_env_source, make_vec_env
from moma.errors import ConfigError


def fifty():
    return gym.make("Pendulum-v1", max_episode_steps=50)


def swing(obs):
    return np.clip(-2.0 * obs[:, :1], -2.0, 2.0)


def test_each_kind_becomes_a_source_named_by_its_id():
    plain = as_env_source("Pendulum-v1")
    assert isinstance(plain, EnvSource) and plain == "Pendulum-v1" and plain.kind == "id" and plain.copies
    assert plain.rebuildable and plain.record() == {"id": "Pendulum-v1", "kind": "id", "kwargs": {}}
    short = as_env_source("Pendulum-v1", max_episode_steps=50)
    assert short.record()["kwargs"] == {"max_episode_steps": 50}
    assert short.make().spec.max_episode_steps == 50  # a new copy, with its kwargs
    inst = fifty()
    lent = as_env_source(inst)
    assert lent == "Pendulum-v1" and lent.kind == "instance" and not lent.copies and not lent.rebuildable
    assert lent.make().unwrapped is inst.unwrapped  # the instance itself, never gym.make(spec.id)
    made = as_env_source(fifty)
    assert made.kind == "factory" and made.copies and not made.rebuildable
    a, b = made.make(), made.make()
    assert a is not b and a.spec.max_episode_steps == 50
    assert made.spaces()[0].shape == (3,)
    assert as_env_source(made) is made


@pytest.mark.parametrize("bad, words", [
    (3, "expected an environment id"),
    ("", "empty string"),
    (lambda: 5, "returned a int, not a gymnasium.Env"),
    (lambda x: x, "with no arguments failed"),
])
def test_what_is_not_an_env_is_refused_in_one_line(bad, words):
    with pytest.raises(ConfigError, match=words) as err:
        as_env_source(bad)
    assert "\n" not in str(err.value)


def test_kwargs_go_with_an_id_only():
    with pytest.raises(ConfigError, match="go with an environment id"):
        as_env_source(fifty, max_episode_steps=3)


def test_an_instance_is_not_closed_by_the_lender():
    inst = fifty()
    closed = []
    inst.close = lambda: closed.append(1)
    as_env_source(inst).make().close()
    assert closed == []


def test_evaluate_on_an_instance_runs_its_50_step_episodes_and_leaves_it_open():
    inst = fifty()
    result = moma.evaluate(swing, inst, n_episodes=3, seed=0)
    assert result.lengths == (50, 50, 50) and result.env_id == "Pendulum-v1"
    assert result.returns == moma.evaluate(swing, fifty, n_episodes=3, seed=0).returns  # same seeds, one copy or three
    inst.reset(seed=0)  # still usable
    assert moma.evaluate(swing, "Pendulum-v1", n_episodes=1, seed=0).lengths == (200,)
    assert moma.evaluate(swing, "Pendulum-v1", n_episodes=1, seed=0, env_kwargs={"max_episode_steps": 50}).lengths == (50,)


def test_collect_demos_from_a_factory_keeps_its_time_limit():
    demos = moma.collect_demos(swing, fifty, n_trajectories=2, seed=0)
    assert [len(t) for t in demos.trajectories] == [50, 50] and demos.env_id == "Pendulum-v1"
    assert all(t.truncated for t in demos.trajectories)


def test_a_vector_env_of_an_instance_is_refused_with_what_to_pass():
    with pytest.raises(ConfigError, match="pass a factory"):
        make_vec_env(fifty(), 2)
    assert make_vec_env(fifty, 2).num_envs == 2


def test_bc_on_an_instance_evaluates_on_it_and_load_asks_for_it_again(tmp_path):
    demos = moma.collect_demos(swing, fifty, n_trajectories=2, seed=0)
    inst = fifty()
    bc = moma.BC(inst, demos=demos, config=moma.BC.Config(steps=20, log_every=10, eval_episodes=1, progress=False), seed=0)
    result = moma.train(bc, 20)
    assert result.evals[-1]["n"] == 1 and moma.evaluate(bc.policy, bc.env_id, n_episodes=2).lengths == (50, 50)
    bc.save(tmp_path / "bc.zip")
    with pytest.raises(ConfigError, match=r"give the environment again: load\(path, env=...\)"):
        moma.BC.load(tmp_path / "bc.zip")
    again = moma.BC.load(tmp_path / "bc.zip", env=fifty)
    assert again.step == 20 and again.env_id.kind == "factory"


def test_a_learner_on_an_id_with_kwargs_is_rebuilt_with_them(tmp_path):
    demos = moma.collect_demos(swing, fifty, n_trajectories=2, seed=0)
    env = as_env_source("Pendulum-v1", max_episode_steps=50)
    bc = moma.BC(env, demos=demos, config=moma.BC.Config(steps=10, log_every=10, progress=False), seed=0).learn(10)
    again = moma.BC.load(bc.save(tmp_path / "bc.zip"))
    assert again.env_id.kwargs == {"max_episode_steps": 50}
    assert moma.evaluate(again.policy, again.env_id, n_episodes=1).lengths == (50,)


def test_adril_trains_on_a_factorys_50_step_episodes_and_refuses_an_instance():
    demos = moma.collect_demos(swing, fifty, n_trajectories=2, seed=0)
    tiny = moma.AdRIL.config_for("Pendulum-v1", steps=160, eval_every=160, eval_episodes=1, learning_starts=50,
                                 train_freq=16, gradient_steps=1, batch_size=32, hidden=[16, 16], buffer_size=1_000,
                                 f_update_every=100)
    learner = moma.AdRIL(fifty, demos=demos, config=tiny, seed=0).learn(160)
    lengths = [info["l"] for info in learner.model.ep_info_buffer]
    assert lengths == [50, 50, 50]
    with pytest.raises(ConfigError, match="several copies") as err:
        moma.AdRIL(fifty(), demos=demos, config=tiny, seed=0)
    assert "\n" not in str(err.value)
