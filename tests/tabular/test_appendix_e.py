import numpy as np
import pytest
from hypothesis import given

from moma.tabular.appendix_e import (
    combined_moment_vectors,
    combined_payoff,
    combined_sup,
    compare_psdp_offq,
    mixed_value_terms,
    offq_solution,
    psdp,
    psdp_step_moments,
)
from moma.tabular import constructions as C
from moma.tabular.mdp import is_stationary, optimal_policy, q_values, random_mdp, random_policy, value
from moma.tabular.payoffs import box_class, linear_class
from .strategies import FAST, mdp_and_policies


@FAST
@given(mdp_and_policies())
def test_mixed_moment_value_expansion_and_lemma_9(case):
    mdp, pi, pi_E = case
    terms = mixed_value_terms(mdp, pi, pi_E)
    assert terms["q_term"] + terms["v_term"] == pytest.approx(terms["gap"], abs=1e-10)
    assert terms["gap"] <= terms["pair_bound"] + 1e-10
    assert terms["gap"] <= terms["lemma9_bound"] + 1e-10


@FAST
@given(mdp_and_policies(max_T=5))
def test_equations_6_and_7_are_exact_for_every_lookahead(case):
    mdp, pi, pi_E = case
    gap = value(mdp, pi_E) - value(mdp, pi)
    Q, _ = q_values(mdp, pi)
    QE, _ = q_values(mdp, pi_E)
    rng = np.random.default_rng(0)
    f, g = rng.normal(size=(2, mdp.T, mdp.S, mdp.A))
    for T_prime in (1, 2, mdp.T, mdp.T + 3):
        assert mdp.T * combined_payoff(mdp, pi, pi_E, -mdp.r, -Q, T_prime) == pytest.approx(gap, abs=1e-10)
        assert mdp.T * combined_payoff(mdp, pi, pi_E, -mdp.r, -QE, T_prime, on_policy=True) == pytest.approx(gap, abs=1e-10)
        for on in (False, True):
            M_f, M_g = combined_moment_vectors(mdp, pi, pi_E, T_prime, on)
            direct = combined_payoff(mdp, pi, pi_E, f, g, T_prime, on)
            assert np.sum(M_f * f) + np.sum(M_g * g) == pytest.approx(direct, abs=1e-12)
        # with F_r containing -r and F_Q containing -Q^pi: the gap is under T sup (off-Q bound)
        sup = combined_sup(mdp, pi, pi_E, T_prime, box_class(1.0, stationary=True), box_class(float(mdp.T)))
        assert gap <= mdp.T * sup + 1e-10


@FAST
@given(mdp_and_policies())
def test_psdp_step_moments_decompose_the_gap(case):
    mdp, pi, pi_E = case
    m = psdp_step_moments(mdp, pi, pi_E)
    gap = value(mdp, pi_E) - value(mdp, pi)
    assert -mdp.T * np.sum(m * mdp.r[None]) == pytest.approx(gap, abs=1e-10)
    assert gap <= mdp.T * np.abs(m).sum() + 1e-10  # -r in the box [-1, 1]


def test_psdp_on_a_realizable_expert_matches_exactly():
    rng = np.random.default_rng(3)
    mdp = random_mdp(4, 3, 5, rng)
    pi_E = random_policy(mdp, rng)
    res = psdp(mdp, pi_E)
    assert res.policy.shape == (5, 4, 3)
    assert np.all(res.step_values <= 1e-9) and abs(res.gap) <= 1e-9
    # the step values it reports are those of its own policy
    m = psdp_step_moments(mdp, res.policy, pi_E)
    assert np.allclose(np.abs(m).sum((1, 2)), res.step_values, atol=1e-9)


def test_psdp_with_reward_features_returns_a_non_stationary_policy_with_no_gap():
    # UNICYCLE with the single reward feature r: PSDP only has to match expected future cost,
    # and near the end of the episode leaving s_1 costs nothing, so a different action is as good
    con = C.unicycle(6)
    phi = con.mdp.r[:, :, None]  # f = w r
    res = psdp(con.mdp, con.expert, linear_class(phi, stationary=True))
    assert abs(res.gap) <= 1e-9 and np.all(res.step_values <= 1e-9)
    offq_pi, offq_sup = offq_solution(con.mdp, con.expert)
    assert offq_sup <= 1e-12 and value(con.mdp, offq_pi) == pytest.approx(value(con.mdp, con.expert))
    cmp = compare_psdp_offq(con.mdp, con.expert, linear_class(phi, stationary=True))
    assert abs(cmp["psdp_gap"]) <= 1e-9 and abs(cmp["offq_gap"]) <= 1e-9
    assert cmp["offq_departure"] <= 1e-12
    # at the last step PSDP may pick a_2 in s_1 (it costs nothing within the horizon)
    assert cmp["psdp_departure"] > 0.5 and not is_stationary(res.policy)


def test_offq_solution_with_a_linear_class_is_at_most_the_expert_and_optimal():
    rng = np.random.default_rng(8)
    mdp = random_mdp(3, 3, 3, rng)
    pi_E = optimal_policy(mdp)[0]
    phi = rng.normal(size=(3, 3, 2))
    cls = linear_class(phi, bound=1.0, constraint="box", stationary=False)
    pi, sup = offq_solution(mdp, pi_E, cls)
    assert sup <= 1e-9
    from moma.tabular.payoffs import sup_payoff

    # no random policy does better than the LP's optimum (0 here, the expert's)
    assert all(sup_payoff(2, mdp, random_policy(mdp, rng), pi_E, cls) >= sup - 1e-12 for _ in range(20))
