"""The three moment-matching payoffs, their moment classes and exact best responses of f.

Every payoff is linear in f, so we compute it once as a *moment vector* M of shape (T, S, A):

    U_j(pi, f) = sum_{t, s, a} M_j[t, s, a] f_t(s, a)

(a stationary f, shape (S, A), is the same f at every t). With the expert pi_E (reward convention):

- U_1, reward moments:  M_1[t] = (rho^pi_t - rho^E_t) / T
- U_2, off-policy Q:    M_2[t, s, a] = d^E_t(s) (pi_t(a|s) - pi_E,t(a|s)) / T
- U_3, on-policy Q:     M_3[t, s, a] = (rho^pi_t(s, a) - d^pi_t(s) pi_E,t(a|s)) / T

These are the payoffs of the docs' Concepts page (the paper's Table 1). By the performance-difference lemma (PDL)
J(pi_E) - J(pi) = T U_1(pi, -r) = T U_2(pi, -Q^pi) = T U_3(pi, -Q^E), which is what every upper
bound of Table 1 rests on.

Which moments depend on t. The reward r(s, a) is stationary, so U_1's class is stationary by
default (the paper's F: S x A -> [-1, 1]). The Q-functions that the PDL puts into U_2 and U_3 are
Q_t, which depend on t in a finite-horizon MDP, so their classes are non-stationary by default
(f_t: S x A -> [-B, B] with B = T, since |Q_t| <= T when |r| <= 1). Every class here can be switched either way.
Appendix E.1 (Lemma 9) needs non-stationary reward-payoff moments too, for the same reason.

A sup over a class of a linear function is its support function: the dual norm of M for box
classes (closed form), a small LP (HiGHS) for linear classes whose values must stay in [-B, B].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.optimize import linprog

from moma.errors import ConfigError
from moma.tabular.mdp import TabularMDP, as_policy, occupancy, q_values, state_occupancy, value

MOMENT_NAMES = {1: "reward", 2: "off-Q", 3: "on-Q"}

Constraint = Literal["box", "l2", "values"]


def check_moment(j: int) -> int:
    if j not in MOMENT_NAMES:
        raise ConfigError(f"moment j = {j!r}, expected 1 (reward), 2 (off-Q) or 3 (on-Q)")
    return int(j)


@dataclass(frozen=True)
class MomentClass:
    """A class F of moments f_t(s, a).

    Attributes:
        bound: B. Full box class: every f with values in [-B, B]. Linear class: the radius of
            the constraint on w.
        stationary: f the same at every t (shape (S, A)) or one f_t per step.
        features: None for the full box class, else phi of shape (S, A, K): f = w . phi(s, a).
        constraint: for linear classes, ``"box"`` (|w_k| <= B), ``"l2"`` (||w||_2 <= B) or
            ``"values"`` (|w . phi(s, a)| <= B for every (s, a): the box class restricted to the
            span of phi, an LP).
    """

    bound: float = 1.0
    stationary: bool = False
    features: np.ndarray | None = field(default=None, repr=False)
    constraint: Constraint = "box"

    def __post_init__(self) -> None:
        if not np.isfinite(self.bound) or self.bound <= 0:
            raise ConfigError(f"bound = {self.bound}, expected a finite B > 0")
        if self.constraint not in ("box", "l2", "values"):
            raise ConfigError(f"constraint = {self.constraint!r}, expected 'box', 'l2' or 'values'")
        if self.features is not None:
            phi = np.array(self.features, dtype=np.float64)
            if phi.ndim != 3:
                raise ConfigError(f"features have shape {phi.shape}, expected (S, A, K)")
            if not np.all(np.isfinite(phi)):
                raise ConfigError("features contain non-finite values")
            phi.setflags(write=False)
            object.__setattr__(self, "features", phi)
        elif self.constraint != "box":
            raise ConfigError("constraint applies to linear classes only: pass features")

    @property
    def is_box(self) -> bool:
        return self.features is None

    def describe(self) -> str:
        time = "stationary" if self.stationary else "per-step"
        if self.is_box:
            return f"box [-{self.bound:g}, {self.bound:g}], {time}"
        return f"linear K={self.features.shape[2]}, {self.constraint} B={self.bound:g}, {time}"


def box_class(bound: float = 1.0, stationary: bool = False) -> MomentClass:
    """Every f with values in [-bound, bound]."""
    return MomentClass(bound=bound, stationary=stationary)


def linear_class(features, bound: float = 1.0, constraint: Constraint = "box",
                 stationary: bool = False) -> MomentClass:
    """f = w . phi(s, a) with phi of shape (S, A, K) and w constrained by ``constraint``."""
    return MomentClass(bound=bound, stationary=stationary, features=features, constraint=constraint)


def default_class(j: int, mdp: TabularMDP) -> MomentClass:
    """The default classes: reward moments stationary in [-1, 1]; Q moments per step in
    [-T, T] (they must contain Q_t^pi or Q_t^E, which have |Q_t| <= T when |r| <= 1)."""
    j = check_moment(j)
    if j == 1:
        return box_class(1.0, stationary=True)
    return box_class(float(mdp.T), stationary=False)


def payoff_scale(cls: MomentClass) -> float:
    """k: sup |U_j| over all policies and f of a box class, 2B (each step's moment vector has
    L1 norm at most 2 / T). Psi{eps}(U_j) returns a k eps-approximate equilibrium."""
    return 2.0 * cls.bound


# ---------------------------------------------------------------------------------------------
# Moment vectors and payoffs


def moment_vector(j: int, mdp: TabularMDP, pi, pi_E) -> np.ndarray:
    """(T, S, A) M_j(pi) with U_j(pi, f) = sum(M_j * f); see the module docstring."""
    j = check_moment(j)
    pi = as_policy(pi, mdp)
    pi_E = as_policy(pi_E, mdp, "pi_E")
    T = mdp.T
    if j == 1:
        return (occupancy(mdp, pi) - occupancy(mdp, pi_E)) / T
    if j == 2:
        return state_occupancy(mdp, pi_E)[:, :, None] * (pi - pi_E) / T
    d = state_occupancy(mdp, pi)
    return d[:, :, None] * (pi - pi_E) / T


def as_moment(f, mdp: TabularMDP) -> np.ndarray:
    """(T, S, A) f from a stationary (S, A) or per-step (T, S, A) array."""
    f = np.asarray(f, dtype=np.float64)
    if f.shape == (mdp.S, mdp.A):
        return np.broadcast_to(f, (mdp.T, mdp.S, mdp.A))
    if f.shape != (mdp.T, mdp.S, mdp.A):
        raise ConfigError(f"f has shape {f.shape}, expected (S, A) or (T, S, A)")
    return f


def payoff(j: int, mdp: TabularMDP, pi, pi_E, f) -> float:
    """U_j(pi, f) for f of shape (S, A) or (T, S, A)."""
    return float(np.sum(moment_vector(j, mdp, pi, pi_E) * as_moment(f, mdp)))


def payoff_reference(j: int, mdp: TabularMDP, pi, pi_E, f) -> float:
    """U_j(pi, f) written as expectations, as the Concepts page writes it (a check on moment_vector)."""
    j = check_moment(j)
    pi, pi_E = as_policy(pi, mdp), as_policy(pi_E, mdp, "pi_E")
    f = as_moment(f, mdp)
    T = mdp.T
    if j == 1:
        return float((np.sum(occupancy(mdp, pi) * f) - np.sum(occupancy(mdp, pi_E) * f)) / T)
    # E_{a ~ pi(s)} f_t(s, a) and E_{a ~ pi_E(s)} f_t(s, a), both (T, S)
    f_pi, f_E = (pi * f).sum(-1), (pi_E * f).sum(-1)
    d = state_occupancy(mdp, pi_E if j == 2 else pi)
    return float(np.sum(d * (f_pi - f_E)) / T)


# ---------------------------------------------------------------------------------------------
# Best responses of the f player


def best_response(M: np.ndarray, cls: MomentClass) -> tuple[float, np.ndarray]:
    """The exact sup over F of sum(M * f) and a maximiser f of shape (T, S, A).

    Box classes in closed form: sup = B ||M||_1 at f = B sign(M) (summed over t first when
    stationary). Linear classes: with v = sum M phi, the dual norm of v for ``box`` (B ||v||_1)
    and ``l2`` (B ||v||_2) constraints, an LP for ``values``.
    """
    M = np.asarray(M, dtype=np.float64)
    T = M.shape[0]
    Ms = M.sum(axis=0, keepdims=True) if cls.stationary else M  # (T', S, A), T' in {1, T}
    B = cls.bound
    if cls.is_box:
        f = B * np.sign(Ms)
        return float(B * np.abs(Ms).sum()), np.broadcast_to(f, M.shape).copy()
    phi = cls.features
    if phi.shape[:2] != M.shape[1:]:
        raise ConfigError(f"features have shape {phi.shape}, expected (S, A, K) = {M.shape[1:]} + (K,)")
    v = np.einsum("tsa,sak->tk", Ms, phi)  # (T', K)
    w = np.zeros_like(v)
    for i, vi in enumerate(v):
        if cls.constraint == "box":
            w[i] = B * np.sign(vi)
        elif cls.constraint == "l2":
            n = np.linalg.norm(vi)
            w[i] = B * vi / n if n > 0 else 0.0
        else:
            w[i] = _values_lp(vi, phi.reshape(-1, phi.shape[2]), B)
    f = np.einsum("tk,sak->tsa", w, phi)
    val = float(np.sum(v * w))
    return val, np.broadcast_to(f, (T,) + M.shape[1:]).copy()


def _values_lp(v: np.ndarray, Phi: np.ndarray, B: float) -> np.ndarray:
    """argmax_w v . w s.t. -B <= Phi w <= B (Phi of shape (S A, K)), by HiGHS.

    The feasible set is unbounded along the null space of Phi, where v . w is constant for any
    v in the row space of Phi (always the case here: v = Phi^T m), so we add |w_k| <= a large box
    only to keep HiGHS's problem bounded; it never binds at an optimum that matters.
    """
    K = Phi.shape[1]
    big = 1e6 * B
    res = linprog(
        c=-v,
        A_ub=np.vstack([Phi, -Phi]),
        b_ub=np.full(2 * Phi.shape[0], B),
        bounds=[(-big, big)] * K,
        method="highs",
    )
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on the best-response LP: {res.message}")
    return res.x


def sup_payoff(j: int, mdp: TabularMDP, pi, pi_E, cls: MomentClass | None = None) -> float:
    """sup_{f in F} U_j(pi, f) (``default_class(j)`` when cls is None). The game's value is 0
    (pi_E attains 0 against every f, and f = 0 gives 0), so this is also pi's equilibrium gap."""
    cls = default_class(j, mdp) if cls is None else cls
    return best_response(moment_vector(j, mdp, pi, pi_E), cls)[0]


def imitation_gap(mdp: TabularMDP, pi, pi_E) -> float:
    """J(pi_E) - J(pi) under the MDP's reward."""
    return value(mdp, pi_E) - value(mdp, pi)


def recoverability(mdp: TabularMDP, pi_E) -> float:
    """H of (pi_E, F_QE): max_{t, s} (max_a Q^E_t(s, a) - min_a Q^E_t(s, a)).

    U_3 is unchanged when f_t(s, .) is shifted by any g_t(s), so a box of half-width H / 2 holds
    Q^E_t up to such a shift, and |f(s, a) - E_{a' ~ pi_E} f(s, a')| <= H for all its members:
    this is the H of Table 1's on-Q bound O(eps H T).
    """
    Q, _ = q_values(mdp, pi_E)
    return float((Q.max(axis=2) - Q.min(axis=2)).max())
