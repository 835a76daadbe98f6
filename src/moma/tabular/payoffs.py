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

Adding a moment class
---------------------
A moment class is an implementation of the ``MomentClass`` protocol (an abstract base class).
The solvers, the bounds and Appendix E call only its methods, never ask which kind it is, so a
new kind is one subclass and no edit elsewhere. ``BoxClass`` and ``LinearClass`` are the two
kinds moma ships (``box_class`` and ``linear_class`` build them). A kind sets ``bound`` (the B
of the payoff scale k = 2B) and ``stationary``, and implements:

- ``best_response(M)``: the exact sup of sum(M * f) over the class and a maximiser, for every
  payoff, ``sup_payoff`` and the primal solver. ``describe()``: one line for tables.
- For the dual solver, its parameters x (f itself for a box, w for a linear class):
  ``initial_params``, ``to_moment`` (x -> f), ``gradient`` (its adjoint), ``project`` onto the
  class and ``dual_step`` (how much the parametrisation scales the gradient).
- For the exact LPs (``bounds.max_gap_lp``, ``appendix_e.psdp``, ``appendix_e.offq_solution``):
  ``l1_form``, when the sup is an L1 norm c ||G M||_1 (the class is the image of a box), with
  ``fold_steps`` (inherited: sums over t when stationary). For the off-Q search
  (``bounds.max_gap_offq``): ``box_widths``, when the class is a box.

What a kind cannot do it leaves to the base class, which raises a ``ConfigError`` naming the
class and the missing method. The per-step box |f_t| <= T - t (the range of Q_t), for one:

    @dataclass(frozen=True)
    class StepsLeftBox(MomentClass):
        T: int
        stationary = False

        @property
        def bound(self):
            return float(self.T)

        def widths(self):                                  # (T, 1, 1): T - t
            return (self.T - np.arange(self.T, dtype=float))[:, None, None]

        def describe(self):
            return f"box |f_t| <= {self.T} - t"

        def best_response(self, M):
            return float(np.sum(self.widths() * np.abs(M))), self.widths() * np.sign(M)

        # the dual solver: x is f itself
        def initial_params(self, T, S, A): return np.zeros((T, S, A))
        def to_moment(self, x, T): return x
        def gradient(self, M): return M
        def project(self, x): return np.clip(x, -self.widths(), self.widths())
        def dual_step(self, eta, T): return eta

        # the exact LPs and the off-Q search
        def l1_form(self, T, S, A): return self.widths()[:, :, :1] * np.eye(S * A), 1.0
        def box_widths(self, T, S): return np.broadcast_to(self.widths()[:, :, 0], (T, S))

and then ``solve_dual(2, mdp, pi_E, delta, cls=StepsLeftBox(mdp.T))``, ``sup_payoff``,
``bounds.max_gap_lp`` and the rest take it as they take the built-in kinds.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from moma.errors import ConfigError
from moma.tabular.mdp import TabularMDP, as_policy, occupancy, q_values, state_occupancy, value

MOMENT_NAMES = {1: "reward", 2: "off-Q", 3: "on-Q"}

Constraint = Literal["box", "l2", "values"]


def check_moment(j: int) -> int:
    if j not in MOMENT_NAMES:
        raise ConfigError(f"moment j = {j!r}, expected 1 (reward), 2 (off-Q) or 3 (on-Q)")
    return int(j)


class _MomentClassMeta(abc.ABCMeta):
    """Keeps ``MomentClass(bound=..., stationary=..., features=..., constraint=...)`` working:
    called on the protocol itself, it builds the ``BoxClass`` or ``LinearClass`` those fields
    describe, as it did when MomentClass was one dataclass."""

    def __call__(cls, *args, **kwargs):
        if cls is MomentClass:
            return _from_fields(*args, **kwargs)
        return super().__call__(*args, **kwargs)


class MomentClass(abc.ABC, metaclass=_MomentClassMeta):
    """The protocol every moment class F implements; see "Adding a moment class" above.

    Attributes (every kind):
        bound: B, the range the payoff scale k = 2B (``payoff_scale``) and Lemma 8's Q_M
            (``solvers.q_range``) are written with: |f| <= B for a box, the radius on w for a
            linear class.
        stationary: f the same at every t, or one f_t per step.
    """

    bound: float
    stationary: bool

    # -- what every kind says: its best response and its name ----------------------------------

    @abc.abstractmethod
    def best_response(self, M: np.ndarray) -> tuple[float, np.ndarray]:
        """The exact sup over F of sum(M * f) for M of shape (T, S, A), and a maximiser f of
        shape (T, S, A)."""

    @abc.abstractmethod
    def describe(self) -> str:
        """One line for tables and logs."""

    def payoff_scale(self) -> float:
        """k = 2B: sup |U_j| over all policies and f (each step's moment vector has L1 norm at
        most 2 / T)."""
        return 2.0 * self.bound

    # -- its parameters: what the dual solver's f player moves ---------------------------------

    def initial_params(self, T: int, S: int, A: int) -> np.ndarray:
        """x_0 = 0, in the shape of the class's parameters (f itself for a box)."""
        raise self._unsupported("the dual solver (initial_params)")

    def to_moment(self, x: np.ndarray, T: int) -> np.ndarray:
        """f(x), broadcast to (T, S, A)."""
        raise self._unsupported("the dual solver (to_moment)")

    def gradient(self, M: np.ndarray) -> np.ndarray:
        """d sum(M * f(x)) / dx for M of shape (T, S, A): the adjoint of ``to_moment``."""
        raise self._unsupported("the dual solver (gradient)")

    def project(self, x: np.ndarray) -> np.ndarray:
        """Euclidean projection of parameters x onto the class."""
        raise self._unsupported("the dual solver (project)")

    def dual_step(self, eta: float, T: int) -> float:
        """The f player's base step, from eta, the step for a per-step box: divided by how much
        more the payoff's gradient moves per unit of x (T for a stationary class, whose
        gradient sums T steps; max ||phi||^2 for a linear one)."""
        raise self._unsupported("the dual solver (dual_step)")

    # -- an L1 form: what the exact LPs of ``bounds`` and ``appendix_e`` need ------------------

    def fold_steps(self, X, T: int, S: int, A: int):
        """X, whose T S A rows are moment entries (t-major), folded onto the class's time rows:
        summed over t for a stationary class, unchanged otherwise (works on sparse matrices)."""
        if not self.stationary:
            return X
        Sum = sp.hstack([sp.identity(S * A)] * T, format="csr")  # sums the T steps
        return Sum @ X

    def l1_form(self, T: int, S: int, A: int) -> tuple[np.ndarray, float]:
        """(G, c): G of shape (R, K, S A), R the class's time rows (1 if stationary, else T),
        such that sup_f sum(M * f) = c sum_r ||G[r] M_r||_1, M_r the rows of ``fold_steps(M)``.
        Kinds that are not the image of a box have none (the default raises ConfigError)."""
        raise self._unsupported("an exact LP (l1_form)")

    def l1_operator(self, T: int, S: int, A: int) -> tuple[sp.csr_matrix, float]:
        """``l1_form`` as one sparse block-diagonal matrix over the folded rows, and c."""
        G, scale = self.l1_form(T, S, A)
        return sp.block_diag([sp.csr_matrix(g) for g in G], format="csr"), scale

    def box_widths(self, T: int, S: int) -> np.ndarray:
        """(T, S) half-widths b when the class is the box |f_t(s, a)| <= b_t(s) (every action
        alike), which the off-Q search needs; other kinds raise ConfigError."""
        raise self._unsupported("the off-Q search (box_widths)")

    def _unsupported(self, what: str) -> ConfigError:
        return ConfigError(f"{type(self).__name__} ({self.describe()}) does not support {what}")


def _check_bound(bound: float) -> None:
    if not np.isfinite(bound) or bound <= 0:
        raise ConfigError(f"bound = {bound}, expected a finite B > 0")


def _time_rows(M: np.ndarray, stationary: bool) -> np.ndarray:
    """(T', S, A), T' in {1, T}: M summed over t for a stationary class."""
    return M.sum(axis=0, keepdims=True) if stationary else M


@dataclass(frozen=True)
class BoxClass(MomentClass):
    """Every f with values in [-B, B] (one f_t per step, or one f for all steps)."""

    bound: float = 1.0
    stationary: bool = False

    def __post_init__(self) -> None:
        _check_bound(self.bound)

    # the fields of the one-dataclass MomentClass, kept for code that reads them
    is_box = True
    features = None
    constraint = "box"

    def describe(self) -> str:
        time = "stationary" if self.stationary else "per-step"
        return f"box [-{self.bound:g}, {self.bound:g}], {time}"

    def best_response(self, M: np.ndarray) -> tuple[float, np.ndarray]:
        """sup = B ||M||_1 at f = B sign(M), summed over t first when stationary."""
        M = np.asarray(M, dtype=np.float64)
        Ms = _time_rows(M, self.stationary)
        B = self.bound
        f = B * np.sign(Ms)
        return float(B * np.abs(Ms).sum()), np.broadcast_to(f, M.shape).copy()

    def initial_params(self, T: int, S: int, A: int) -> np.ndarray:
        return np.zeros((1 if self.stationary else T, S, A))

    def to_moment(self, x: np.ndarray, T: int) -> np.ndarray:
        return np.broadcast_to(x, (T,) + x.shape[1:])

    def gradient(self, M: np.ndarray) -> np.ndarray:
        return _time_rows(M, self.stationary)

    def project(self, x: np.ndarray) -> np.ndarray:
        return np.clip(x, -self.bound, self.bound)

    def dual_step(self, eta: float, T: int) -> float:
        return eta / (T if self.stationary else 1)

    def l1_form(self, T: int, S: int, A: int) -> tuple[np.ndarray, float]:
        rows = 1 if self.stationary else T
        return np.broadcast_to(np.eye(S * A), (rows, S * A, S * A)), self.bound

    def box_widths(self, T: int, S: int) -> np.ndarray:
        return np.full((T, S), self.bound)


@dataclass(frozen=True)
class LinearClass(MomentClass):
    """f = w . phi(s, a), phi of shape (S, A, K), with w (one per step, or one for all steps)
    constrained by ``constraint``: ``"box"`` (|w_k| <= B), ``"l2"`` (||w||_2 <= B) or
    ``"values"`` (|w . phi(s, a)| <= B for every (s, a): the box class restricted to the span
    of phi, an LP)."""

    features: np.ndarray = field(repr=False)
    bound: float = 1.0
    constraint: Constraint = "box"
    stationary: bool = False

    def __post_init__(self) -> None:
        _check_bound(self.bound)
        if self.constraint not in ("box", "l2", "values"):
            raise ConfigError(f"constraint = {self.constraint!r}, expected 'box', 'l2' or 'values'")
        phi = np.array(self.features, dtype=np.float64)
        if phi.ndim != 3:
            raise ConfigError(f"features have shape {phi.shape}, expected (S, A, K)")
        if not np.all(np.isfinite(phi)):
            raise ConfigError("features contain non-finite values")
        phi.setflags(write=False)
        object.__setattr__(self, "features", phi)

    is_box = False

    def describe(self) -> str:
        time = "stationary" if self.stationary else "per-step"
        return f"linear K={self.features.shape[2]}, {self.constraint} B={self.bound:g}, {time}"

    def best_response(self, M: np.ndarray) -> tuple[float, np.ndarray]:
        """With v = sum M phi: the dual norm of v for ``box`` (B ||v||_1) and ``l2``
        (B ||v||_2) constraints, an LP for ``values``."""
        M = np.asarray(M, dtype=np.float64)
        T = M.shape[0]
        Ms = _time_rows(M, self.stationary)
        B = self.bound
        phi = self.features
        if phi.shape[:2] != M.shape[1:]:
            raise ConfigError(f"features have shape {phi.shape}, expected (S, A, K) = {M.shape[1:]} + (K,)")
        v = np.einsum("tsa,sak->tk", Ms, phi)  # (T', K)
        w = np.zeros_like(v)
        for i, vi in enumerate(v):
            if self.constraint == "box":
                w[i] = B * np.sign(vi)
            elif self.constraint == "l2":
                n = np.linalg.norm(vi)
                w[i] = B * vi / n if n > 0 else 0.0
            else:
                w[i] = _values_lp(vi, phi.reshape(-1, phi.shape[2]), B)
        f = np.einsum("tk,sak->tsa", w, phi)
        val = float(np.sum(v * w))
        return val, np.broadcast_to(f, (T,) + M.shape[1:]).copy()

    def initial_params(self, T: int, S: int, A: int) -> np.ndarray:
        return np.zeros((1 if self.stationary else T, self.features.shape[2]))

    def to_moment(self, x: np.ndarray, T: int) -> np.ndarray:
        f = np.einsum("tk,sak->tsa", x, self.features)
        return np.broadcast_to(f, (T,) + f.shape[1:])

    def gradient(self, M: np.ndarray) -> np.ndarray:
        return np.einsum("tsa,sak->tk", _time_rows(M, self.stationary), self.features)

    def project(self, x: np.ndarray) -> np.ndarray:
        B = self.bound
        if self.constraint == "box":
            return np.clip(x, -B, B)
        if self.constraint == "l2":
            n = np.linalg.norm(x, axis=-1, keepdims=True)
            return x * np.minimum(1.0, B / np.maximum(n, 1e-300))
        raise ConfigError("the dual solver supports box classes and linear 'box' / 'l2' classes")

    def dual_step(self, eta: float, T: int) -> float:
        eta = eta / (T if self.stationary else 1)
        return eta / max(float(np.max(np.sum(self.features**2, axis=-1))), 1e-12)

    def l1_form(self, T: int, S: int, A: int) -> tuple[np.ndarray, float]:
        if self.constraint != "box":
            raise ConfigError(f"an exact LP needs box classes or linear classes with 'box' on w, "
                              f"not {self.describe()}")
        rows = 1 if self.stationary else T
        G = self.features.reshape(S * A, -1).T  # (K, S A)
        return np.broadcast_to(G, (rows,) + G.shape), self.bound


def _from_fields(bound: float = 1.0, stationary: bool = False, features=None,
                 constraint: Constraint = "box") -> MomentClass:
    """The one-dataclass constructor: a box class when features is None, else a linear one."""
    _check_bound(bound)
    if constraint not in ("box", "l2", "values"):
        raise ConfigError(f"constraint = {constraint!r}, expected 'box', 'l2' or 'values'")
    if features is not None:
        return LinearClass(features=features, bound=bound, constraint=constraint, stationary=stationary)
    if constraint != "box":
        raise ConfigError("constraint applies to linear classes only: pass features")
    return BoxClass(bound=bound, stationary=stationary)


def box_class(bound: float = 1.0, stationary: bool = False) -> MomentClass:
    """Every f with values in [-bound, bound]."""
    return BoxClass(bound=bound, stationary=stationary)


def linear_class(features, bound: float = 1.0, constraint: Constraint = "box",
                 stationary: bool = False) -> MomentClass:
    """f = w . phi(s, a) with phi of shape (S, A, K) and w constrained by ``constraint``."""
    return LinearClass(features=features, bound=bound, constraint=constraint, stationary=stationary)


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
    return cls.payoff_scale()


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
    """The exact sup over F of sum(M * f) and a maximiser f of shape (T, S, A):
    ``cls.best_response(M)``.

    Box classes in closed form: sup = B ||M||_1 at f = B sign(M) (summed over t first when
    stationary). Linear classes: with v = sum M phi, the dual norm of v for ``box`` (B ||v||_1)
    and ``l2`` (B ||v||_2) constraints, an LP for ``values``.
    """
    return cls.best_response(M)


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
