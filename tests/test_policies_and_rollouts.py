import gymnasium as gym
import numpy as np
import pytest
import torch

from moma.data import Normalizer
from moma.errors import DataError
from moma.evaluation import EvalResult, evaluate
from moma.policies import MomaPolicy, load_policy
from moma.rollout import run_episodes


def box(n, lo=-1.0, hi=1.0):
    return gym.spaces.Box(lo, hi, (n,), np.float32)


def test_save_load_round_trip_continuous(tmp_path):
    torch.manual_seed(0)
    norm = Normalizer(np.arange(3.0), np.ones(3) * 2)
    p = MomaPolicy(box(3, -np.inf, np.inf), box(2, -2.0, 2.0), hidden=(8, 8), obs_normalizer=norm, meta={"algo": "bc"})
    q = load_policy(p.save(tmp_path / "p.zip"))
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    np.testing.assert_allclose(p.act(obs), q.act(obs))
    a = q.act(obs)
    assert a.shape == (5, 2) and (np.abs(a) <= 2.0).all()
    assert q.meta == {"algo": "bc"} and q.obs_normalizer is not None
    single, state = q.predict(obs[0])
    assert single.shape == (2,) and state is None


def test_categorical_policy_and_sb3_evaluate_policy(tmp_path):
    from stable_baselines3.common.evaluation import evaluate_policy

    from moma.envs import make_env

    p = MomaPolicy(box(4, -np.inf, np.inf), gym.spaces.Discrete(2), hidden=(16,), activation="tanh")
    q = load_policy(p.save(tmp_path / "c.zip"))
    obs = np.zeros((3, 4), dtype=np.float32)
    assert q.act(obs).dtype == np.int64 and q.act(obs).shape == (3,)
    mean, std = evaluate_policy(q, make_env("CartPole-v1"), n_eval_episodes=2)  # SB3 accepts it
    assert mean > 0


def test_load_policy_errors(tmp_path):
    (tmp_path / "x.zip").write_bytes(b"nope")
    with pytest.raises(DataError, match="not a moma policy"):
        load_policy(tmp_path / "x.zip")
    with pytest.raises(DataError, match="no such file"):
        load_policy(tmp_path / "missing.zip")


def test_episodes_do_not_depend_on_the_number_of_copies():
    rng_policy = lambda obs: (obs[:, 2] > 0).astype(np.int64)  # noqa: E731  a deterministic CartPole rule
    one = run_episodes(rng_policy, "CartPole-v1", 5, seed=7, n_envs=1)
    many = run_episodes(rng_policy, "CartPole-v1", 5, seed=7, n_envs=3)
    assert [e.trajectory.meta["seed"] for e in many] == [7, 8, 9, 10, 11]
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a.trajectory.obs, b.trajectory.obs)
        assert a.ret == b.ret
    t = one[0].trajectory
    assert t.has_final_obs and t.terminated != t.truncated and t.meta["return"] == one[0].ret


def test_eval_result_statistics():
    r = EvalResult("E", returns=(1.0, 2.0, 3.0, 4.0), lengths=(1, 1, 1, 1), seeds=(0, 1, 2, 3), expert_return=5.0)
    assert r.mean == 2.5
    assert r.std == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    assert r.stderr == pytest.approx(r.std / 2)
    assert r.normalized == pytest.approx(0.5)
    assert EvalResult("E", (1.0,), (1,), (0,), expert_return=-100.0).normalized is None
    r2 = EvalResult("E", (3.0,), (1,), (0,), expert_return=5.0, random_return=1.0)
    assert r2.normalized == pytest.approx(0.5)


def test_evaluate_records_seeds_and_uses_the_reference():
    r = evaluate(lambda obs: np.zeros(len(obs), dtype=np.int64), "CartPole-v1", n_episodes=4, seed=100)
    assert r.seeds == (100, 101, 102, 103) and r.expert_return == 500.0 and r.n == 4
    assert all(length == ret for length, ret in zip(r.lengths, r.returns))  # +1 per step on CartPole
