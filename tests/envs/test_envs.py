import numpy as np
import pytest

from moma.envs import ENVS, TruncateObservation, make_env, make_vec_env
from moma.errors import ConfigError


@pytest.mark.parametrize("env_id", list(ENVS))
def test_every_registered_env_makes_and_steps(env_id):
    env = make_env(env_id, seed=0)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs.astype(env.observation_space.dtype)) or obs.shape == env.observation_space.shape
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert np.isfinite(r)
    env.close()


def test_truncated_lunar_lander_hides_the_legs_but_keeps_the_full_state():
    env = make_env("moma/LunarLanderTruncated-v3")
    assert env.observation_space.shape == (6,)
    obs, info = env.reset(seed=3)
    full = info["full_obs"]
    assert full.shape == (8,)
    np.testing.assert_array_equal(obs, full[:6])
    ref = make_env("LunarLander-v3")
    ref_obs, _ = ref.reset(seed=3)
    np.testing.assert_array_equal(full, ref_obs)  # the same episode, seen whole
    obs, _, _, _, info = env.step(0)
    ref_obs, *_ = ref.step(0)
    np.testing.assert_array_equal(info["full_obs"], ref_obs)
    np.testing.assert_array_equal(obs, ref_obs[:6])


def test_truncate_observation_checks_its_argument():
    with pytest.raises(ValueError, match="keep must lie in 1..7"):
        TruncateObservation(make_env("LunarLander-v3"), keep=8)


def test_vec_env_and_bad_ids():
    vec = make_vec_env("CartPole-v1", 3, seed=0)
    obs, _ = vec.reset(seed=[0, 1, 2])
    assert obs.shape == (3, 4)
    vec.close()
    with pytest.raises(ConfigError, match="cannot make environment 'NoSuchEnv-v9'"):
        make_env("NoSuchEnv-v9")


def test_same_seed_same_episode():
    a, b = make_env("Pendulum-v1"), make_env("Pendulum-v1")
    np.testing.assert_array_equal(a.reset(seed=11)[0], b.reset(seed=11)[0])
    assert not np.array_equal(a.reset(seed=11)[0], a.reset(seed=12)[0])
