"""The dual solver's step: the default backtracking step reaches delta where Theorem 1's fixed
schedule stalls, and a run that ends at max_iter says so."""

import warnings

import numpy as np
import pytest

from moma.tabular.mdp import TabularMDP, optimal_policy
from moma.tabular.payoffs import sup_payoff
from moma.tabular.solvers import NotReachedWarning, solve_dual, solve_primal


def _ring(T=20):
    """A user's own 4-state ring: a_0 moves clockwise (slipping in place 10% of the time), a_1
    stays; staying in state 3 pays 1. The default classes' fixed step lr = 1 (the old default)
    does not reach delta = 0.02 for U_2 and U_3 here in 2000 iterations; lr = 5 does in tens."""
    S = 4
    P = np.zeros((S, 2, S))
    for s in range(S):
        P[s, 0, (s + 1) % S], P[s, 0, s] = 0.9, 0.1
        P[s, 1, s] = 1.0
    r = np.zeros((S, 2))
    r[3, 1] = 1.0
    return TabularMDP(P=P, r=r, init=np.eye(S)[0], T=T, name="ring")


@pytest.mark.parametrize("j", [1, 2, 3])
def test_dual_default_step_reaches_delta_on_a_ring_without_a_warning(j):
    mdp = _ring()
    pi_E = optimal_policy(mdp)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", NotReachedWarning)
        res = solve_dual(j, mdp, pi_E, delta=0.02)
    assert res.reached and res.n_iter <= 50
    assert sup_payoff(j, mdp, res.policy, pi_E) == res.best_gap <= 0.02
    assert np.all(res.reg_gaps >= -1e-12)


def test_dual_warns_when_the_budget_ends_first():
    mdp = _ring()
    pi_E = optimal_policy(mdp)[0]
    with pytest.warns(NotReachedWarning, match=r"delta = 0.02 in 2 iterations.*max_iter"):
        res = solve_dual(3, mdp, pi_E, delta=0.02, max_iter=2)
    assert not res.reached and res.n_iter == 2 and res.best_gap > 0.02
    with pytest.warns(NotReachedWarning, match=r"solve_primal\(j=3\) did not reach delta = 0.02 in 1 "):
        assert not solve_primal(3, mdp, pi_E, delta=0.02, max_iter=1).reached


def test_dual_fixed_step_keeps_theorem1_schedule_and_warns_where_it_stalls():
    # a number lr is the old fixed schedule, unchanged: lr = 5 reaches delta on the ring, lr = 1
    # stalls, now with a warning that names the default step
    mdp = _ring()
    pi_E = optimal_policy(mdp)[0]
    fast = solve_dual(2, mdp, pi_E, delta=0.02, lr=5.0)
    assert fast.reached and fast.n_iter < 100
    with pytest.warns(NotReachedWarning, match=r"delta = 0.02 in 300 iterations.*lr=None"):
        slow = solve_dual(2, mdp, pi_E, delta=0.02, lr=1.0, max_iter=300)
    assert not slow.reached
