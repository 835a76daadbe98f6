import numpy as np
import pytest
from hypothesis import given

from moma.errors import ConfigError
from moma.tabular.mdp import (
    TabularMDP,
    as_policy,
    occupancy,
    optimal_policy,
    policy_entropy,
    q_values,
    random_policy,
    soft_value_iteration,
    state_occupancy,
    value,
    value_from_occupancy,
)
from .strategies import FAST, mdp_and_policies


def _valid():
    P = np.zeros((2, 2, 2))
    P[:, :, 0] = 1.0
    return dict(P=P, r=np.zeros((2, 2)), init=np.array([1.0, 0.0]), T=3)


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(P=np.full((2, 2, 2), 0.4)), ["P[0, 0, :]", "sum to 1"]),
        (dict(P=np.zeros((2, 2, 3))), ["P has shape", "(S, A, S)"]),
        (dict(P=np.array([[[1.5, -0.5], [1, 0]], [[1, 0], [1, 0]]])), ["P[0, 0, 1]", ">= 0"]),
        (dict(r=np.zeros((2, 3))), ["r has shape", "(2, 2)"]),
        (dict(r=np.array([[0.0, np.nan], [0, 0]])), ["r[0, 1]", "finite"]),
        (dict(init=np.array([0.5, 0.4])), ["init", "sum to 1"]),
        (dict(init=np.ones(3) / 3), ["init has shape"]),
        (dict(T=0), ["T = 0", ">= 1"]),
        (dict(T=2.5), ["T = 2.5"]),
    ],
)
def test_bad_mdps_raise_config_errors_naming_the_field(change, words):
    kwargs = {**_valid(), **change}
    with pytest.raises(ConfigError) as err:
        TabularMDP(**kwargs)
    for w in words:
        assert w in str(err.value)


def test_mdp_arrays_are_read_only_copies():
    kw = _valid()
    mdp = TabularMDP(**kw)
    kw["P"][0, 0, 0] = 0.0  # the caller's array changes, the MDP's does not
    assert mdp.P[0, 0, 0] == 1.0
    with pytest.raises(ValueError):
        mdp.r[0, 0] = 1.0


def test_bad_policies_raise():
    mdp = TabularMDP(**_valid())
    with pytest.raises(ConfigError, match="expected \\(T, S, A\\)"):
        as_policy(np.ones((2, 3)) / 3, mdp)
    with pytest.raises(ConfigError, match="sum to 1"):
        as_policy(np.full((2, 2), 0.3), mdp)


def test_stationary_policy_is_broadcast():
    mdp = TabularMDP(**_valid())
    pi = as_policy(np.array([[0.2, 0.8], [1.0, 0.0]]), mdp)
    assert pi.shape == (3, 2, 2) and np.all(pi[2] == pi[0])


@FAST
@given(mdp_and_policies())
def test_occupancies_sum_to_one_at_every_step(case):
    mdp, pi, _ = case
    d, rho = state_occupancy(mdp, pi), occupancy(mdp, pi)
    np.testing.assert_allclose(d.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rho.sum((1, 2)), 1.0, atol=1e-12)
    assert rho.sum() == pytest.approx(mdp.T)
    np.testing.assert_allclose(d[0], mdp.init)


@FAST
@given(mdp_and_policies())
def test_value_from_occupancy_equals_dynamic_programming(case):
    mdp, pi, _ = case
    assert value_from_occupancy(mdp, occupancy(mdp, pi)) == pytest.approx(value(mdp, pi), abs=1e-10)


def test_value_of_a_hand_worked_chain():
    # two states, one action moving 0 -> 1 -> 1; rewards 1 in state 0, 2 in state 1; T = 3
    P = np.zeros((2, 1, 2))
    P[:, 0, 1] = 1.0
    mdp = TabularMDP(P=P, r=[[1.0], [2.0]], init=[1.0, 0.0], T=3)
    assert value(mdp, np.ones((2, 1))) == pytest.approx(1 + 2 + 2)


@FAST
@given(mdp_and_policies())
def test_performance_difference_lemma_both_directions(case):
    mdp, pi, pi_E = case
    gap = value(mdp, pi_E) - value(mdp, pi)
    Q, V = q_values(mdp, pi)
    QE, VE = q_values(mdp, pi_E)
    dE, d = state_occupancy(mdp, pi_E), state_occupancy(mdp, pi)
    # J(pi_E) - J(pi) = sum_t E_{d^E_t}[E_{pi_E} Q^pi_t - V^pi_t]
    forward = np.sum(dE * ((pi_E * Q).sum(-1) - V[:-1]))
    # = sum_t E_{d^pi_t}[V^E_t - E_pi Q^E_t]
    backward = np.sum(d * (VE[:-1] - (pi * QE).sum(-1)))
    assert abs(gap - forward) < 1e-10
    assert abs(gap - backward) < 1e-10


@FAST
@given(mdp_and_policies())
def test_optimal_policy_beats_random_policies(case):
    mdp, pi, pi_E = case
    star, _, V = optimal_policy(mdp)
    assert value(mdp, star) == pytest.approx(mdp.init @ V[0], abs=1e-12)
    assert value(mdp, star) >= max(value(mdp, pi), value(mdp, pi_E)) - 1e-12


@FAST
@given(mdp_and_policies())
def test_soft_value_iteration_maximises_entropy_regularised_return(case):
    mdp, pi, pi_E = case
    alpha = 0.3
    soft, _, V = soft_value_iteration(mdp, alpha)
    objective = lambda p: value(mdp, p) + alpha * policy_entropy(mdp, p)  # noqa: E731
    assert objective(soft) == pytest.approx(mdp.init @ V[0], abs=1e-10)
    assert objective(soft) >= max(objective(pi), objective(pi_E)) - 1e-10


@FAST
@given(mdp_and_policies())
def test_entropy_lies_in_the_range_lemma_8_uses(case):
    mdp, pi, _ = case
    H = policy_entropy(mdp, pi)
    assert 0 <= H <= mdp.T * np.log(mdp.A) + 1e-12
    uniform = np.full((mdp.S, mdp.A), 1 / mdp.A)
    assert policy_entropy(mdp, uniform) == pytest.approx(mdp.T * np.log(mdp.A))


def test_soft_value_iteration_at_zero_temperature_is_optimal():
    rng = np.random.default_rng(3)
    from moma.tabular.mdp import random_mdp

    mdp = random_mdp(3, 2, 4, rng)
    assert value(mdp, soft_value_iteration(mdp, 0.0)[0]) == pytest.approx(value(mdp, optimal_policy(mdp)[0]))
    assert value(mdp, soft_value_iteration(mdp, 1e-4)[0]) == pytest.approx(value(mdp, optimal_policy(mdp)[0]), abs=1e-3)
    with pytest.raises(ConfigError, match="alpha"):
        soft_value_iteration(mdp, -1.0)
    assert random_policy(mdp, rng).shape == (4, 3, 2)
