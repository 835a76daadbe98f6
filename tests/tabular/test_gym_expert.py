import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from moma.errors import ConfigError
from moma.experts.base import Expert
from moma.tabular import constructions as C
from moma.tabular.expert import TabularExpert
from moma.tabular.gym_env import TabularEnv
from moma.tabular.mdp import TabularMDP, optimal_policy, random_mdp, value


def _episode_return(env, expert, seed, rng=None, deterministic=True):
    obs, _ = env.reset(seed=seed)
    total, steps, truncated = 0.0, 0, False
    while not truncated:
        obs, r, terminated, truncated, info = env.step(expert.act(obs, deterministic, rng))
        assert not terminated
        total, steps = total + r, steps + 1
    return total, steps


@pytest.mark.parametrize("include_time", [False, True])
def test_env_passes_gymnasiums_checker_and_truncates_at_T(include_time):
    mdp = random_mdp(3, 2, 4, np.random.default_rng(0))
    env = TabularEnv(mdp, include_time=include_time)
    check_env(env, skip_render_check=True)
    assert env.observation_space.n == (12 if include_time else 3) and env.action_space.n == 2
    obs, info = env.reset(seed=1)
    for t in range(4):
        obs, _, _, truncated, info = env.step(0)
        assert env.observation_space.contains(obs)
        assert truncated == (t == 3) and info["t"] == t + 1
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_reset_seeding_is_reproducible():
    mdp = random_mdp(5, 2, 6, np.random.default_rng(1))
    expert = TabularExpert(mdp, np.full((5, 2), 0.5))
    runs = [[TabularEnv(mdp).reset(seed=s)[0] for s in range(10)] for _ in range(2)]
    assert runs[0] == runs[1]
    a = _episode_return(TabularEnv(mdp), expert, 3, np.random.default_rng(0), deterministic=False)
    b = _episode_return(TabularEnv(mdp), expert, 3, np.random.default_rng(0), deterministic=False)
    assert a == b


def test_monte_carlo_return_of_the_optimal_expert_matches_its_exact_value():
    mdp = random_mdp(3, 2, 5, np.random.default_rng(2))
    expert = TabularExpert.optimal(mdp, include_time=True)
    env = TabularEnv(mdp, include_time=True)
    returns = [_episode_return(env, expert, seed)[0] for seed in range(600)]
    exact = value(mdp, optimal_policy(mdp)[0])
    assert np.mean(returns) == pytest.approx(exact, abs=4 * np.std(returns) / np.sqrt(600) + 1e-9)


def test_expert_fits_the_expert_interface_and_acts_on_batches():
    con = C.unicycle(10)
    expert = TabularExpert.optimal(con.mdp)  # UNICYCLE's optimum is stationary (a_1 everywhere)
    assert isinstance(expert, Expert)
    assert expert.act(np.array([0, 1, 0])).tolist() == [0, 0, 0]
    assert expert.act(0) == 0 and np.ndim(expert.act(0)) == 0
    ret, steps = _episode_return(TabularEnv(con.mdp), expert, 0)
    assert ret == 0.0 and steps == 10
    with pytest.raises(ConfigError, match="observations"):
        expert.act(np.array([2]))


def test_stochastic_expert_samples_its_policy():
    mdp = C.reward_gap_mdp(3).mdp
    expert = TabularExpert(mdp, np.array([[0.25, 0.75]]))
    acts = expert.act(np.zeros(4000, dtype=int), deterministic=False, rng=np.random.default_rng(0))
    assert acts.mean() == pytest.approx(0.75, abs=0.03)
    assert np.all(expert.act(np.zeros(5, dtype=int)) == 1)


def test_time_dependent_optimum_needs_time_in_the_observation():
    # state 0: a_0 pays 1 now, a_1 pays 0 now and moves to state 1 where a stay pays 3 per step.
    # With many steps left a_1 is optimal, at the last step a_0 is: no stationary optimum.
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[0, 1, 1] = 1.0
    P[1, :, 1] = 1.0
    mdp = TabularMDP(P=P, r=[[1.0, 0.0], [3.0, 3.0]], init=[1.0, 0.0], T=4)
    with pytest.raises(ConfigError, match="include_time=True"):
        TabularExpert.optimal(mdp)
    expert = TabularExpert.optimal(mdp, include_time=True)
    # observation t * S + s: state 0 at t = 0 -> a_1, at t = 3 -> a_0
    assert expert.act(np.array([0, 3 * 2 + 0])).tolist() == [1, 0]
    with pytest.raises(ConfigError, match="non-stationary"):
        TabularExpert(mdp, optimal_policy(mdp)[0], include_time=False)
