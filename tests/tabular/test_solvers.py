import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from moma.errors import ConfigError
from moma.tabular.bounds import lemma8_check, lemma8_sweep
from moma.tabular.mdp import optimal_policy, random_mdp, random_policy
from moma.tabular.payoffs import default_class, payoff_scale, sup_payoff
from moma.tabular.solvers import q_range, solve_dual, solve_primal, theorem1_parameters

# relative targets: delta = 0.05 k, k the payoff's scale (modest, so the tests stay fast)
REL_DELTA = 0.05


@st.composite
def game(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    mdp = random_mdp(draw(st.integers(2, 4)), draw(st.integers(2, 3)), draw(st.integers(2, 5)), rng)
    expert = random_policy(mdp, rng) if draw(st.booleans()) else optimal_policy(mdp)[0]
    return mdp, expert, draw(st.sampled_from([1, 2, 3]))


@settings(max_examples=12, deadline=None)
@given(game())
def test_primal_reaches_the_target(case):
    mdp, pi_E, j = case
    delta = REL_DELTA * payoff_scale(default_class(j, mdp))
    res = solve_primal(j, mdp, pi_E, delta)
    assert res.reached and res.n_iter == len(res.gaps) < 2000
    # the returned policy's gap, recomputed from scratch, is within delta
    assert sup_payoff(j, mdp, res.policy, pi_E) == pytest.approx(res.best_gap) and res.best_gap <= delta
    assert res.best_gap == pytest.approx(res.gaps.min())


@settings(max_examples=12, deadline=None)
@given(game())
def test_dual_reaches_the_target(case):
    mdp, pi_E, j = case
    delta = REL_DELTA * payoff_scale(default_class(j, mdp))
    res = solve_dual(j, mdp, pi_E, delta)
    assert res.reached and res.n_iter == len(res.gaps) == len(res.reg_gaps) < 2000
    assert sup_payoff(j, mdp, res.policy, pi_E) <= delta
    alpha, delta_prime = theorem1_parameters(delta, mdp, q_range(j, default_class(j, mdp)))
    assert res.alpha == alpha and res.delta_prime == delta_prime
    assert np.all(res.reg_gaps >= -1e-12)  # a duality gap


def test_primal_gaps_fall_and_the_best_iterate_is_returned():
    rng = np.random.default_rng(2)
    mdp = random_mdp(3, 3, 4, rng)
    pi_E = optimal_policy(mdp)[0]
    res = solve_primal(3, mdp, pi_E, delta=1e-3 * payoff_scale(default_class(3, mdp)), max_iter=400)
    assert res.gaps[-1] < 0.1 * res.gaps[0]
    assert res.best_gap == res.gaps.min()


def test_theorem1_parameters_follow_the_supplementary():
    mdp = random_mdp(3, 4, 5, np.random.default_rng(0))
    alpha, dp = theorem1_parameters(0.2, mdp, q_max=2.0)
    assert alpha == pytest.approx(0.2 / (2 * 5 * (np.log(4) + np.log(3))))
    assert dp == pytest.approx(0.2**2 * alpha / (32 * 4.0))
    # and 1/delta' = 64 Q_M^2 T (ln|A| + ln|S|) / delta^3, as the proof says
    assert 1 / dp == pytest.approx(64 * 4.0 * 5 * (np.log(4) + np.log(3)) / 0.2**3)
    with pytest.raises(ConfigError, match="delta"):
        theorem1_parameters(0.0, mdp, 1.0)


def test_solvers_are_deterministic():
    mdp = random_mdp(3, 2, 4, np.random.default_rng(9))
    pi_E = optimal_policy(mdp)[0]
    for solve in (solve_primal, solve_dual):
        a, b = solve(1, mdp, pi_E, 0.05), solve(1, mdp, pi_E, 0.05)
        assert np.array_equal(a.policy, b.policy) and np.array_equal(a.gaps, b.gaps)


def test_lemma8_bound_holds_on_random_mdps():
    checks = lemma8_sweep(n_mdps=3, seed=1)
    assert len(checks) == 27
    assert all(c.holds for c in checks)
    # the check is not vacuous: with few iterations some regularised gaps are far from 0, and the
    # entropy term alone is below the measured sup U somewhere (the sqrt term is doing work)
    assert any(c.reg_gap > 1e-3 for c in checks)
    assert any(c.sup_u > c.entropy_term for c in checks)


def test_lemma8_with_a_converging_solver_approaches_the_entropy_term():
    # delta -> 0: pi_hat -> pi^R, which Lemma 8 puts within alpha T (ln|A| + ln|S|)
    mdp = random_mdp(3, 2, 3, np.random.default_rng(4))
    pi_E = random_policy(mdp, np.random.default_rng(5))
    short, long = (lemma8_check(mdp, pi_E, 1, alpha=0.05, n_iter=n) for n in (5, 400))
    assert short.holds and long.holds
    assert long.reg_gap < 0.5 * short.reg_gap and long.sup_u < short.sup_u
    assert long.sup_u <= long.entropy_term
