"""What an expert may answer: per-observation callables are vectorised or refused in one line, and
every interactive label is checked against the action space before it is used or stored."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import moma
from moma.errors import ConfigError, DataError
from moma.experts.base import CallableExpert, batched
from moma.experts.interactive import as_interactive_expert, check_labels
from moma.rollout import collect_round

CARTPOLE_OBS = gym.spaces.Box(-np.inf, np.inf, (4,))
TWO = gym.spaces.Discrete(2)
UNIT = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def per_observation(o):
    return int(o[2] > 0)


def per_batch(o):
    return (o[:, 2] > 0).astype(np.int64)


# -- callables ---------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 5])
def test_a_per_observation_callable_is_vectorised(n):
    obs = np.zeros((n, 4))
    obs[::2, 2] = 1.0
    act = batched(per_observation, CARTPOLE_OBS, TWO)
    assert act(obs).tolist() == [1 - i % 2 for i in range(n)] and act.per_observation
    batch = batched(per_batch, CARTPOLE_OBS, TWO)
    assert batch(obs).tolist() == act(obs).tolist() and batch.per_observation is False


def test_a_batched_callable_is_called_once_per_batch_from_the_first():
    """A stochastic expert draws as it would unwrapped: the probe's answer is the first batch's."""
    calls = []

    def expert(o):
        calls.append(len(o))
        return (o[:, 2] > 0).astype(np.int64)

    act = batched(expert, CARTPOLE_OBS, TWO)
    act(np.zeros((3, 4)))
    act(np.zeros((2, 4)))
    assert calls == [3, 2]


def test_a_continuous_per_observation_callable_gives_actions_of_the_space():
    act = batched(lambda o: np.clip(o[:2], -1, 1), gym.spaces.Box(-5, 5, (3,)), UNIT)
    out = act(np.arange(9.0).reshape(3, 3))
    assert out.shape == (3, 2) and act.per_observation


def test_a_callable_that_fits_neither_way_is_refused_in_one_line():
    act = batched(lambda o: np.zeros(7), CARTPOLE_OBS, TWO)
    with pytest.raises(ConfigError, match="an expert callable takes a batch of observations") as err:
        act(np.zeros((3, 4)))
    assert "\n" not in str(err.value) and "returned shape (7,)" in str(err.value)


def test_evaluate_and_collect_demos_take_the_per_observation_lambda():
    """Today's user's lambda: it crashed deep in the rollout with a bare IndexError."""
    result = moma.evaluate(lambda o: int(o[2] > 0), "CartPole-v1", n_episodes=2, seed=0)
    assert result.returns == moma.evaluate(per_batch, "CartPole-v1", n_episodes=2, seed=0).returns
    demos = moma.collect_demos(lambda o: int(o[2] > 0), "CartPole-v1", n_trajectories=2, seed=0)
    assert tuple(t.ret for t in demos.trajectories) == result.returns  # the same seeds, 0 and 1
    expert = CallableExpert(per_observation, CARTPOLE_OBS, TWO)
    assert expert.act(np.array([0, 0, 1.0, 0])) == 1  # one observation in, one action out


def test_an_interactive_labeler_vectorises_a_per_observation_callable():
    labeler = as_interactive_expert(per_observation, "CartPole-v1")
    assert labeler.label(np.array([[0, 0, 1.0, 0], [0, 0, -1.0, 0]])).tolist() == [1, 0]


# -- labels ------------------------------------------------------------------------------------


def test_good_labels_pass_unchanged():
    labels = np.array([0, 1, 1])
    out, clipped = check_labels(labels, TWO, 3, "round 2")
    assert np.array_equal(out, labels) and out.dtype == labels.dtype and clipped == 0
    out, clipped = check_labels(np.array([[0.5, -0.5]], np.float32), UNIT, 1, "round 2")
    assert out.tolist() == [[0.5, -0.5]] and clipped == 0
    assert check_labels(np.array([1.0, 0.0]), TWO, 2, "r")[0].dtype == np.int64  # whole floats become integers


@pytest.mark.parametrize("labels, space, n, words", [
    (np.array([0, 7]), TWO, 2, r"round 3, state 1: the expert's label 7 is not an action of Discrete\(2\)"),
    (np.array([0, 1, 1]), TWO, 2, "the expert gave 3 labels for 2 states"),
    (np.int64(1), TWO, 2, "the expert gave one label for 2 states"),
    (np.array([9, -1, 0]), TWO, 3, r"state 0: the expert's label 9 .*\(2 of 3 labels out of range\)"),
    (np.array([0.0, 0.7]), TWO, 2, r"state 1: the expert's label 0.7 is not an integer.*refused, not truncated"),
    (np.array([[0, 1]]), TWO, 1, r"shape \(1, 2\), expected \(1,\)"),
    (np.array(["a", "b"]), TWO, 2, "dtype <U1"),
    (np.zeros((2, 3)), UNIT, 2, r"shape \(2, 3\)"),
    (np.array([[0.0, np.nan]]), UNIT, 1, "state 0: the expert's label .* is not finite"),
])
def test_bad_labels_are_refused_naming_the_round_and_state(labels, space, n, words):
    with pytest.raises(DataError, match=words) as err:
        check_labels(labels, space, n, "round 3")
    assert str(err.value).startswith("round 3") and "\n" not in str(err.value)


def test_box_labels_outside_the_bounds_are_clipped_and_counted():
    out, clipped = check_labels(np.array([[2.0, 0.0], [0.5, 0.5], [-3.0, 9.0]]), UNIT, 3, "round 1")
    assert out.tolist() == [[1.0, 0.0], [0.5, 0.5], [-1.0, 1.0]] and clipped == 2


def _always(action):
    return lambda obs: np.full(len(obs), action)


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_collect_round_refuses_an_action_outside_the_space_at_every_beta(beta):
    expert = as_interactive_expert(_always(7), "CartPole-v1")
    with pytest.raises(DataError, match=r"round 4.*label 7 is not an action of Discrete\(2\)"):
        collect_round(_always(0), expert, "CartPole-v1", 1, round_index=4, seed=0, beta=beta)


class OneTooMany:
    """An expert object (its act is trusted to take batches) that answers one label too many."""

    def act(self, obs, deterministic=True, rng=None):
        return np.zeros(len(obs) + 1, np.int64)


def test_collect_round_refuses_one_label_too_many_and_truncation():
    too_many = as_interactive_expert(OneTooMany(), "CartPole-v1")
    with pytest.raises(DataError, match=r"round 1: the expert gave \d+ labels for \d+ states"):
        collect_round(_always(0), too_many, "CartPole-v1", 1, round_index=1, seed=0, beta=0.0)
    fraction = as_interactive_expert(lambda obs: np.full(len(obs), 0.7), "CartPole-v1")
    with pytest.raises(DataError, match="not an integer"):
        collect_round(_always(0), fraction, "CartPole-v1", 1, round_index=1, seed=0, beta=0.0)


def test_collect_round_clips_and_counts_box_labels():
    env = lambda: gym.make("Pendulum-v1", max_episode_steps=10)  # noqa: E731
    wild = as_interactive_expert(lambda obs: np.full((len(obs), 1), 5.0), "Pendulum-v1")
    learner = lambda obs: np.zeros((len(obs), 1), np.float32)  # noqa: E731
    data = collect_round(learner, wild, env, 2, round_index=1, seed=0, beta=0.0)
    assert data.clipped_labels == 20 and (data.expert_actions == 2.0).all()  # Pendulum's bound
    tame = as_interactive_expert(lambda obs: np.full((len(obs), 1), 1.5), "Pendulum-v1")
    assert collect_round(learner, tame, env, 2, round_index=1, seed=0, beta=0.0).clipped_labels == 0
    own = collect_round(None, wild, env, 1, round_index=0, seed=0, beta=1.0)  # the executed actions are clipped too
    assert own.clipped_labels == 10 and (own.expert_actions == 2.0).all()
