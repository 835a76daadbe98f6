import numpy as np
import pytest

from moma.errors import ConfigError
from moma.tabular import constructions as C
from moma.tabular.mdp import as_policy, value
from moma.tabular.payoffs import box_class, recoverability, sup_payoff


@pytest.mark.parametrize("T", [2, 5, 30])
@pytest.mark.parametrize("eps", [0.0, 0.01, 0.3, 1.0])
def test_unicycle_gap_matches_lemma_7_closed_form(T, eps):
    con = C.unicycle(T)
    pi = C.unicycle_learner(T, eps)
    gap = value(con.mdp, con.expert) - value(con.mdp, pi)
    assert gap == pytest.approx(C.unicycle_gap(T, eps), abs=1e-10)
    # hand value at T = 2: leave at t = 1 with prob eps, then pay 1 once
    if T == 2:
        assert gap == pytest.approx(eps)


def test_unicycle_learner_errs_eps_on_its_own_states_and_loses_order_eps_T_squared():
    T, eps = 100, 0.001
    con = C.unicycle(T)
    pi = C.unicycle_learner(T, eps)
    assert C.on_policy_error(con.mdp, pi, con.expert) == pytest.approx(eps)
    # no error is possible in s_2 (its actions are one): even taking a_2 there is no error
    err = C.classification_error(con.mdp, as_policy([[1 - eps, eps], [0.0, 1.0]], con.mdp), con.expert)
    assert np.all(err[:, 1] == 0) and np.allclose(err[:, 0], eps)
    # Omega(eps T^2): the closed form is about eps T^2 / 2 when eps T is small
    assert C.unicycle_gap(T, eps) == pytest.approx(eps * T**2 / 2, rel=0.05)
    # yet its on-Q moments are matched to eps: sup U_3 <= k eps with the class of half-width H / 2
    cls = box_class(recoverability(con.mdp, con.expert) / 2)
    assert sup_payoff(3, con.mdp, pi, con.expert, cls) <= 2 * cls.bound * eps + 1e-12


def test_off_q_trap_learner_that_leaves_never_returns():
    T, q = 20, 0.1
    con = C.off_q_trap(T)
    # deviates in s_0 with probability q, takes a_1 in s_1 (into the trap)
    pi = as_policy([[1 - q, q], [0.0, 1.0], [1.0, 0.0]], con.mdp)
    gap = value(con.mdp, con.expert) - value(con.mdp, pi)
    # leaving at step t (prob q (1-q)^(t-1)) costs T - t: s_1 once, then the trap
    t = np.arange(1, T + 1)
    assert gap == pytest.approx(np.sum(q * (1 - q) ** (t - 1) * (T - t)))
    # U_2 only sees s_0: the trap behaviour is invisible to it
    sup2 = sup_payoff(2, con.mdp, pi, con.expert)
    pi_recovering = as_policy([[1 - q, q], [1.0, 0.0], [1.0, 0.0]], con.mdp)
    assert sup_payoff(2, con.mdp, pi_recovering, con.expert) == pytest.approx(sup2)
    assert value(con.mdp, pi_recovering) > value(con.mdp, pi)


def test_recoverable_chain_expert_pays_H_for_a_mistake():
    T, H = 15, 3
    con = C.recoverable_mdp(T, H)
    assert con.mdp.S == H + 1 and value(con.mdp, con.expert) == 0.0
    # one forced mistake at t = 0, then the expert's actions: cost H
    pi = con.expert.copy()
    pi[0, 0] = [0.0, 1.0]
    assert value(con.mdp, con.expert) - value(con.mdp, pi) == pytest.approx(H)
    assert recoverability(con.mdp, con.expert) == pytest.approx(H)


def test_reward_gap_mdp_loses_eps_T():
    T, eps = 40, 0.05
    con = C.reward_gap_mdp(T)
    pi = as_policy([[1 - eps, eps]], con.mdp)
    assert value(con.mdp, con.expert) - value(con.mdp, pi) == pytest.approx(eps * T)


def test_constructions_reject_bad_parameters():
    with pytest.raises(ConfigError, match="T = 1"):
        C.unicycle(1)
    with pytest.raises(ConfigError, match="H = 0"):
        C.recoverable_mdp(5, 0)
    with pytest.raises(ConfigError, match="eps"):
        C.unicycle_learner(5, 1.5)
