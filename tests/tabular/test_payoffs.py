import itertools

import numpy as np
import pytest
from hypothesis import given

from moma.errors import ConfigError
from moma.tabular import constructions as C
from moma.tabular.mdp import q_values, random_mdp, random_policy, value
from moma.tabular.payoffs import (
    best_response,
    box_class,
    default_class,
    linear_class,
    moment_vector,
    payoff,
    payoff_reference,
    payoff_scale,
    recoverability,
    sup_payoff,
)
from .strategies import FAST, mdp_and_policies


@FAST
@given(mdp_and_policies())
def test_moment_vectors_give_the_payoffs_as_written_in_the_notes(case):
    mdp, pi, pi_E = case
    f = np.random.default_rng(0).uniform(-1, 1, (mdp.T, mdp.S, mdp.A))
    for j in (1, 2, 3):
        assert payoff(j, mdp, pi, pi_E, f) == pytest.approx(payoff_reference(j, mdp, pi, pi_E, f), abs=1e-12)
        assert payoff(j, mdp, pi_E, pi_E, f) == pytest.approx(0.0, abs=1e-12)  # the game's value


@FAST
@given(mdp_and_policies())
def test_pdl_puts_the_gap_inside_each_payoff(case):
    mdp, pi, pi_E = case
    gap = value(mdp, pi_E) - value(mdp, pi)
    Q, _ = q_values(mdp, pi)
    QE, _ = q_values(mdp, pi_E)
    assert mdp.T * payoff(1, mdp, pi, pi_E, -mdp.r) == pytest.approx(gap, abs=1e-10)
    assert mdp.T * payoff(2, mdp, pi, pi_E, -Q) == pytest.approx(gap, abs=1e-10)
    assert mdp.T * payoff(3, mdp, pi, pi_E, -QE) == pytest.approx(gap, abs=1e-10)


@FAST
@given(mdp_and_policies())
def test_measured_gaps_never_exceed_the_upper_bounds(case):
    # Table 1's upper bounds: J(pi_E) - J(pi) <= T sup_f U_j for the default classes (|r| <= 1)
    mdp, pi, pi_E = case
    gap = value(mdp, pi_E) - value(mdp, pi)
    for j in (1, 2, 3):
        assert gap <= mdp.T * sup_payoff(j, mdp, pi, pi_E) + 1e-10
    # on-Q with the tight box of half-width H / 2: the O(eps H T) bound
    H = recoverability(mdp, pi_E)
    if H > 0:
        assert gap <= mdp.T * sup_payoff(3, mdp, pi, pi_E, box_class(H / 2)) + 1e-10


def _tiny():
    rng = np.random.default_rng(11)
    mdp = random_mdp(2, 2, 2, rng)
    return mdp, random_policy(mdp, rng), random_policy(mdp, rng)


@pytest.mark.parametrize("stationary", [False, True])
def test_box_best_response_beats_every_vertex(stationary):
    mdp, pi, pi_E = _tiny()
    cls = box_class(1.5, stationary=stationary)
    n = mdp.S * mdp.A * (1 if stationary else mdp.T)
    for j in (1, 2, 3):
        M = moment_vector(j, mdp, pi, pi_E)
        val, f = best_response(M, cls)
        assert val == pytest.approx(np.sum(M * f))
        assert np.all(np.abs(f) <= 1.5 + 1e-12)
        vertex_values = []
        for signs in itertools.product([-1.5, 1.5], repeat=n):
            v = np.array(signs).reshape((1 if stationary else mdp.T, mdp.S, mdp.A))
            vertex_values.append(np.sum(M * np.broadcast_to(v, M.shape)))
        assert val == pytest.approx(max(vertex_values), abs=1e-12)


@pytest.mark.parametrize("constraint", ["box", "l2", "values"])
def test_linear_best_response_beats_the_class_by_brute_force(constraint):
    mdp, pi, pi_E = _tiny()
    phi = np.random.default_rng(5).normal(size=(mdp.S, mdp.A, 2))
    cls = linear_class(phi, bound=1.0, constraint=constraint, stationary=True)
    M = moment_vector(3, mdp, pi, pi_E)
    val, f = best_response(M, cls)
    assert val == pytest.approx(np.sum(M * f), abs=1e-9)
    v = np.einsum("tsa,sak->k", M, phi)
    Phi = phi.reshape(-1, 2)
    if constraint == "values":
        # exact brute force: the polytope |Phi w| <= 1 is bounded (Phi has rank 2), so the max
        # is at a vertex, where two constraints Phi_i w = +-1, Phi_k w = +-1 are active
        vertices = []
        for i, k in itertools.combinations(range(len(Phi)), 2):
            for b in itertools.product([-1.0, 1.0], repeat=2):
                if abs(np.linalg.det(Phi[[i, k]])) > 1e-12:
                    w = np.linalg.solve(Phi[[i, k]], b)
                    if np.all(np.abs(Phi @ w) <= 1 + 1e-9):
                        vertices.append(w)
        brute = max(np.array(vertices) @ v)
        assert val == pytest.approx(brute, abs=1e-9)
    else:
        # the box's vertices, and a fine sample of the circle
        if constraint == "box":
            W = np.array(list(itertools.product([-1.0, 1.0], repeat=2)))
        else:
            ang = np.linspace(0, 2 * np.pi, 20001)
            W = np.stack([np.cos(ang), np.sin(ang)], 1)
        brute = (W @ v).max()
        assert val >= brute - 1e-12
        assert val == pytest.approx(brute, rel=1e-6)
    if constraint == "values":
        assert np.all(np.abs(f) <= 1.0 + 1e-9)


def test_payoff_scale_and_default_classes():
    mdp = C.unicycle(7).mdp
    assert default_class(1, mdp).stationary and default_class(1, mdp).bound == 1.0
    assert not default_class(2, mdp).stationary and default_class(3, mdp).bound == 7.0
    assert payoff_scale(box_class(3.0)) == 6.0
    with pytest.raises(ConfigError, match="moment j"):
        default_class(4, mdp)
    with pytest.raises(ConfigError, match="bound"):
        box_class(0.0)
    with pytest.raises(ConfigError, match="features"):
        linear_class(np.ones((2, 2)))


def test_payoff_scale_bounds_every_payoff():
    mdp, pi, pi_E = _tiny()
    for j in (1, 2, 3):
        cls = box_class(2.0)
        assert sup_payoff(j, mdp, pi, pi_E, cls) <= payoff_scale(cls) + 1e-12


@pytest.mark.parametrize("H", [1, 2, 4])
def test_recoverability_of_the_recoverable_chain_is_H(H):
    con = C.recoverable_mdp(12, H)
    assert recoverability(con.mdp, con.expert) == pytest.approx(H)
    assert recoverability(C.unicycle(12).mdp, C.unicycle(12).expert) == pytest.approx(11)
