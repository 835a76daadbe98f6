"""The MomentClass protocol: a new kind is one class, and the solvers, bounds and Appendix E
take it without an edit. The kind added here is the per-step box |f_t| <= T - t (0-indexed t:
the number of steps left, the tight range of Q_t when |r| <= 1)."""

import itertools
from dataclasses import dataclass

import numpy as np
import pytest

from moma.errors import ConfigError
from moma.tabular import constructions as C
from moma.tabular.appendix_e import offq_solution, psdp
from moma.tabular.bounds import max_gap_lp, max_gap_offq
from moma.tabular.mdp import TabularMDP, q_values, random_mdp, random_policy, value
from moma.tabular.payoffs import (
    BoxClass,
    LinearClass,
    MomentClass,
    box_class,
    linear_class,
    moment_vector,
    payoff,
    sup_payoff,
)
from moma.tabular.solvers import solve_dual, solve_primal


@dataclass(frozen=True)
class StepsLeftBox(MomentClass):
    """Every f with |f_t(s, a)| <= T - t."""

    T: int
    stationary = False

    @property
    def bound(self) -> float:
        return float(self.T)

    def widths(self) -> np.ndarray:
        return (self.T - np.arange(self.T, dtype=np.float64))[:, None, None]  # (T, 1, 1)

    def describe(self) -> str:
        return f"box |f_t| <= {self.T} - t"

    def best_response(self, M):
        return float(np.sum(self.widths() * np.abs(M))), self.widths() * np.sign(M)

    def initial_params(self, T, S, A):
        return np.zeros((T, S, A))

    def to_moment(self, x, T):
        return x

    def gradient(self, M):
        return M

    def project(self, x):
        return np.clip(x, -self.widths(), self.widths())

    def dual_step(self, eta, T):
        return eta

    def l1_form(self, T, S, A):
        return self.widths()[:, :, :1] * np.eye(S * A), 1.0

    def box_widths(self, T, S):
        return np.broadcast_to(self.widths()[:, :, 0], (T, S))


def _vertex_sup(M, widths):
    """Brute force: the max of sum(M * f) over the box's vertices f = +-widths."""
    best = -np.inf
    for signs in itertools.product([-1.0, 1.0], repeat=M.size):
        best = max(best, float(np.sum(M * np.reshape(signs, M.shape) * widths)))
    return best


def _one_state(T):
    """One state, two actions, reward 1 for a_0; the expert always takes a_0."""
    mdp = TabularMDP(P=np.ones((1, 2, 1)), r=[[1.0, 0.0]], init=[1.0], T=T)
    expert = np.zeros((T, 1, 2))
    expert[:, :, 0] = 1.0
    return mdp, expert


def test_best_response_matches_the_vertices_by_brute_force():
    rng = np.random.default_rng(11)
    mdp = random_mdp(2, 2, 2, rng)
    pi, pi_E = random_policy(mdp, rng), random_policy(mdp, rng)
    cls = StepsLeftBox(mdp.T)
    for j in (1, 2, 3):
        M = moment_vector(j, mdp, pi, pi_E)
        val, f = cls.best_response(M)
        assert val == pytest.approx(_vertex_sup(M, cls.widths()), abs=1e-12)
        assert val == pytest.approx(np.sum(M * f), abs=1e-12)
        assert sup_payoff(j, mdp, pi, pi_E, cls) == val  # the payoffs module takes the class


def test_best_response_by_hand_on_one_state():
    # pi takes a_1 with probability p_t: M_2[t] = (-p_t, p_t) / T, so the sup is
    # sum_t (T - t) 2 p_t / T; at T = 2, p = (0.3, 0.1): (2 * 0.6 + 1 * 0.2) / 2 = 0.7
    mdp, expert = _one_state(2)
    pi = np.array([[[0.7, 0.3]], [[0.9, 0.1]]])
    assert sup_payoff(2, mdp, pi, expert, StepsLeftBox(2)) == pytest.approx(0.7, abs=1e-15)


def test_the_class_sits_between_the_unit_and_the_T_box_and_holds_Q_pi():
    rng = np.random.default_rng(3)
    mdp = random_mdp(3, 2, 5, rng)  # rewards in [0, 1]
    pi, pi_E = random_policy(mdp, rng), random_policy(mdp, rng)
    cls = StepsLeftBox(mdp.T)
    for j in (1, 2, 3):
        s = sup_payoff(j, mdp, pi, pi_E, cls)
        assert sup_payoff(j, mdp, pi, pi_E, box_class(1.0)) <= s + 1e-12
        assert s <= sup_payoff(j, mdp, pi, pi_E, box_class(float(mdp.T))) + 1e-12
    # |Q_t| <= T - t, so -Q^pi is in the class and the PDL bound holds with it
    Q, _ = q_values(mdp, pi)
    assert np.all(np.abs(Q) <= cls.widths() + 1e-12)
    gap = value(mdp, pi_E) - value(mdp, pi)
    assert mdp.T * payoff(2, mdp, pi, pi_E, -Q) == pytest.approx(gap, abs=1e-10)
    assert gap <= mdp.T * sup_payoff(2, mdp, pi, pi_E, cls) + 1e-10


@pytest.mark.parametrize("solve", [solve_primal, solve_dual])
def test_both_solvers_run_on_the_new_kind(solve):
    mdp, expert = _one_state(3)
    cls = StepsLeftBox(3)
    res = solve(2, mdp, expert, delta=0.01, cls=cls)
    assert res.reached and res.best_gap <= 0.01
    # by hand: sup_f U_2 = sum_t (T - t) 2 p_t / T with p_t = pi_t(a_1)
    p = res.policy[:, 0, 1]
    assert res.best_gap == pytest.approx(np.sum((3 - np.arange(3)) * 2 * p / 3), abs=1e-12)
    assert res.best_gap == pytest.approx(_vertex_sup(moment_vector(2, mdp, res.policy, expert),
                                                     cls.widths()), abs=1e-12)


@pytest.mark.parametrize("j", [1, 2, 3])
def test_the_dual_solver_on_a_random_mdp_with_the_new_kind(j):
    rng = np.random.default_rng(8)
    mdp = random_mdp(3, 2, 4, rng)
    pi_E = random_policy(mdp, rng)
    res = solve_dual(j, mdp, pi_E, delta=0.05, cls=StepsLeftBox(mdp.T))
    assert res.reached
    assert sup_payoff(j, mdp, res.policy, pi_E, StepsLeftBox(mdp.T)) == res.best_gap <= 0.05
    assert np.all(np.abs(res.f) <= StepsLeftBox(mdp.T).widths() + 1e-12)  # projected onto it


def test_bounds_take_the_new_kind_through_its_l1_form_and_widths():
    con = C.off_q_trap(6)
    T, budget = con.mdp.T, 0.05
    cls = StepsLeftBox(T)
    for j in (1, 3):
        w = max_gap_lp(j, con.mdp, con.expert, budget, cls)
        assert w.sup_u <= budget * (1 + 1e-7)
        # a class inside another puts a looser constraint on the learner: larger worst gaps
        lo = max_gap_lp(j, con.mdp, con.expert, budget, box_class(float(T))).gap
        hi = max_gap_lp(j, con.mdp, con.expert, budget, box_class(1.0)).gap
        assert lo - 1e-9 <= w.gap <= hi + 1e-9
    w = max_gap_offq(con.mdp, con.expert, budget, cls)
    assert w.sup_u <= budget * (1 + 1e-9) and w.gap > 0
    pi, sup_u2 = offq_solution(con.mdp, con.expert, cls)
    assert sup_u2 == pytest.approx(0.0, abs=1e-9)  # pi_E itself is feasible
    with pytest.raises(ConfigError, match="stationary"):
        psdp(con.mdp, con.expert, cls)


@dataclass(frozen=True)
class _OnlyBestResponse(MomentClass):
    bound: float = 1.0
    stationary: bool = False

    def describe(self):
        return "the unit box, best response only"

    def best_response(self, M):
        return float(np.abs(M).sum()), np.sign(M)


def test_a_kind_with_only_a_best_response_runs_the_primal_and_says_what_it_lacks():
    mdp, expert = _one_state(2)
    cls = _OnlyBestResponse()
    assert solve_primal(1, mdp, expert, delta=0.01, cls=cls).reached
    with pytest.raises(ConfigError, match="does not support the dual solver"):
        solve_dual(1, mdp, expert, delta=0.01, cls=cls)
    with pytest.raises(ConfigError, match="does not support an exact LP"):
        max_gap_lp(1, mdp, expert, 0.1, cls)
    with pytest.raises(ConfigError, match="does not support the off-Q search"):
        max_gap_offq(mdp, expert, 0.1, cls)
    with pytest.raises(TypeError):
        type("NoBestResponse", (MomentClass,), {"describe": lambda self: ""})()


def test_the_one_dataclass_constructor_still_builds_both_kinds():
    phi = np.ones((2, 2, 3))
    box = MomentClass(bound=2.0, stationary=True)
    lin = MomentClass(bound=1.5, features=phi, constraint="l2")
    assert isinstance(box, BoxClass) and box == box_class(2.0, stationary=True)
    assert isinstance(lin, LinearClass) and isinstance(lin, MomentClass)
    assert box.is_box and box.features is None and box.constraint == "box"
    assert not lin.is_box and lin.constraint == "l2" and lin.features.shape == (2, 2, 3)
    assert lin.describe() == linear_class(phi, 1.5, "l2").describe() == "linear K=3, l2 B=1.5, per-step"
    assert box.describe() == "box [-2, 2], stationary" and box.payoff_scale() == 4.0
    with pytest.raises(ConfigError, match="bound"):
        MomentClass(bound=0.0)
    with pytest.raises(ConfigError, match="pass features"):
        MomentClass(constraint="l2")
    with pytest.raises(ConfigError, match="constraint"):
        MomentClass(constraint="linf", features=phi)


def test_the_docstrings_example_is_this_class():
    import textwrap

    from moma.tabular import payoffs

    code = payoffs.__doc__.split("for one:\n\n")[1].split("\n\nand then")[0]
    ns = {"np": np, "MomentClass": MomentClass}
    exec("from dataclasses import dataclass\n" + textwrap.dedent(code), ns)
    theirs, ours = ns["StepsLeftBox"](4), StepsLeftBox(4)
    M = np.random.default_rng(1).normal(size=(4, 2, 3))
    assert theirs.best_response(M)[0] == ours.best_response(M)[0]
    for name in ("project", "gradient"):
        assert np.array_equal(getattr(theirs, name)(5 * M), getattr(ours, name)(5 * M))
    assert np.array_equal(theirs.l1_form(4, 2, 3)[0], ours.l1_form(4, 2, 3)[0])
    assert np.array_equal(theirs.box_widths(4, 2), ours.box_widths(4, 2))
