"""Finite-horizon tabular MDPs and exact policy evaluation (numpy float64).

Conventions used throughout ``moma.tabular``:

- S states, A actions, horizon T. Time is 0-indexed in code (t = 0 .. T-1); the paper's
  t = 1 .. T is our t + 1.
- ``P[s, a, s']`` is the transition kernel, ``r[s, a]`` the *reward* (J is maximised). A cost c
  is stored as r = -c (``TabularMDP.from_costs``). The bounds of Table 1 assume |r| <= 1.
- A policy is always handled as a non-stationary array ``pi[t, s, a]`` of shape (T, S, A); a
  stationary (S, A) array is accepted everywhere and broadcast over t by ``as_policy``.
- ``d[t, s]`` is the state distribution at step t, ``rho[t, s, a] = d[t, s] pi[t, s, a]`` the
  state-action occupancy. Each step sums to 1, so the whole occupancy sums to T.
- ``Q[t, s, a]`` and ``V[t, s]`` are rewards-to-go from step t; ``V`` has T + 1 rows with
  ``V[T] = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from moma.errors import ConfigError

_ATOL = 1e-8  # how far a probability row may be from summing to 1


def _check_finite(name: str, x: np.ndarray) -> None:
    if not np.all(np.isfinite(x)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(x))[0])
        raise ConfigError(f"{name}{list(bad)} is {x[bad]}, expected finite values")


def _check_distribution_rows(name: str, x: np.ndarray) -> None:
    """Rows along the last axis must be probability vectors."""
    _check_finite(name, x)
    if np.any(x < -_ATOL):
        bad = tuple(int(i) for i in np.argwhere(x < -_ATOL)[0])
        raise ConfigError(f"{name}{list(bad)} = {x[bad]:.3g}, expected probabilities >= 0")
    sums = x.sum(axis=-1)
    off = np.abs(sums - 1.0) > _ATOL
    if np.any(off):
        bad = tuple(int(i) for i in np.argwhere(off)[0])
        where = f"{name}[{', '.join(map(str, bad))}{', ' if bad else ''}:]"
        raise ConfigError(f"{where} sums to {sums[bad]:.6g}, expected each row to sum to 1")


@dataclass(frozen=True)
class TabularMDP:
    """A finite-horizon MDP, validated when built.

    Attributes:
        P: (S, A, S) transition probabilities, ``P[s, a, :]`` a distribution over next states.
        r: (S, A) reward (a cost c is stored as -c).
        init: (S,) initial state distribution.
        T: horizon (number of decisions), >= 1.
        name: a label for tables and plots.
    """

    P: np.ndarray
    r: np.ndarray
    init: np.ndarray
    T: int
    name: str = "mdp"

    def __post_init__(self) -> None:
        P = np.array(self.P, dtype=np.float64)
        r = np.array(self.r, dtype=np.float64)
        init = np.array(self.init, dtype=np.float64)
        if P.ndim != 3 or P.shape[0] != P.shape[2] or P.shape[0] < 1 or P.shape[1] < 1:
            raise ConfigError(f"P has shape {P.shape}, expected (S, A, S) with S, A >= 1")
        S, A = P.shape[:2]
        _check_distribution_rows("P", P)
        if r.shape != (S, A):
            raise ConfigError(f"r has shape {r.shape}, expected (S, A) = {(S, A)}")
        _check_finite("r", r)
        if init.shape != (S,):
            raise ConfigError(f"init has shape {init.shape}, expected (S,) = {(S,)}")
        _check_distribution_rows("init", init)
        if isinstance(self.T, bool) or not isinstance(self.T, (int, np.integer)) or self.T < 1:
            raise ConfigError(f"T = {self.T!r}, expected an integer horizon >= 1")
        for arr in (P, r, init):
            arr.setflags(write=False)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "init", init)
        object.__setattr__(self, "T", int(self.T))

    @classmethod
    def from_costs(cls, P, c, init, T: int, name: str = "mdp") -> "TabularMDP":
        """Build from a cost c[s, a] (the supplementary's convention, e.g. Lemma 7): r = -c."""
        return cls(P=P, r=-np.asarray(c, dtype=np.float64), init=init, T=T, name=name)

    @property
    def S(self) -> int:
        return self.P.shape[0]

    @property
    def A(self) -> int:
        return self.P.shape[1]

    def with_horizon(self, T: int) -> "TabularMDP":
        return TabularMDP(self.P, self.r, self.init, T, self.name)


# ---------------------------------------------------------------------------------------------
# Policies


def as_policy(pi, mdp: TabularMDP, name: str = "pi") -> np.ndarray:
    """A validated (T, S, A) float64 copy of ``pi``; a stationary (S, A) policy is broadcast."""
    pi = np.array(pi, dtype=np.float64)
    if pi.shape == (mdp.S, mdp.A):
        pi = np.broadcast_to(pi, (mdp.T, mdp.S, mdp.A)).copy()
    if pi.shape != (mdp.T, mdp.S, mdp.A):
        raise ConfigError(
            f"{name} has shape {pi.shape}, expected (T, S, A) = {(mdp.T, mdp.S, mdp.A)} "
            f"or stationary (S, A) = {(mdp.S, mdp.A)}"
        )
    _check_distribution_rows(name, pi)
    return np.clip(pi, 0.0, None)


def uniform_policy(mdp: TabularMDP) -> np.ndarray:
    """(T, S, A) uniform policy."""
    return np.full((mdp.T, mdp.S, mdp.A), 1.0 / mdp.A)


def deterministic_policy(actions, mdp: TabularMDP) -> np.ndarray:
    """(T, S, A) one-hot policy from integer actions of shape (T, S) or stationary (S,)."""
    actions = np.asarray(actions)
    if actions.shape == (mdp.S,):
        actions = np.broadcast_to(actions, (mdp.T, mdp.S))
    if actions.shape != (mdp.T, mdp.S):
        raise ConfigError(f"actions have shape {actions.shape}, expected (T, S) or (S,)")
    if actions.min() < 0 or actions.max() >= mdp.A:
        raise ConfigError(f"actions must lie in [0, {mdp.A}), got {actions.min()}..{actions.max()}")
    pi = np.zeros((mdp.T, mdp.S, mdp.A))
    np.put_along_axis(pi, actions[..., None].astype(np.int64), 1.0, axis=-1)
    return pi


def is_stationary(pi: np.ndarray, atol: float = 1e-12) -> bool:
    """Whether a (T, S, A) policy is the same at every step."""
    return bool(np.allclose(pi, pi[:1], atol=atol, rtol=0.0))


# ---------------------------------------------------------------------------------------------
# Occupancies and values


def state_occupancy(mdp: TabularMDP, pi) -> np.ndarray:
    """(T, S) state distribution d[t, s] = P(s_t = s) under pi, starting from ``mdp.init``."""
    pi = as_policy(pi, mdp)
    d = np.empty((mdp.T, mdp.S))
    d[0] = mdp.init
    for t in range(mdp.T - 1):
        # d_{t+1}(s') = sum_{s,a} d_t(s) pi_t(a|s) P(s'|s,a)
        d[t + 1] = np.einsum("s,sa,sap->p", d[t], pi[t], mdp.P)
    return d


def occupancy(mdp: TabularMDP, pi) -> np.ndarray:
    """(T, S, A) state-action occupancy rho[t, s, a] = P(s_t = s, a_t = a); each step sums to 1."""
    pi = as_policy(pi, mdp)
    return state_occupancy(mdp, pi)[:, :, None] * pi


def _reward_array(mdp: TabularMDP, r) -> np.ndarray:
    """(T, S, A) reward: ``mdp.r`` when r is None, an (S, A) array broadcast over t, or (T, S, A)."""
    r = mdp.r if r is None else np.asarray(r, dtype=np.float64)
    if r.shape == (mdp.S, mdp.A):
        return np.broadcast_to(r, (mdp.T, mdp.S, mdp.A))
    if r.shape != (mdp.T, mdp.S, mdp.A):
        raise ConfigError(f"r has shape {r.shape}, expected (S, A) or (T, S, A)")
    return r


def q_values(mdp: TabularMDP, pi, r=None) -> tuple[np.ndarray, np.ndarray]:
    """Exact Q and V of pi by backward dynamic programming.

    Args:
        r: reward, (S, A) or (T, S, A); defaults to ``mdp.r``.
    Returns:
        Q: (T, S, A), Q[t, s, a] = E[sum_{t' >= t} r_t'(s_t', a_t') | s_t = s, a_t = a].
        V: (T + 1, S), V[t, s] = sum_a pi[t, s, a] Q[t, s, a] and V[T] = 0.
    """
    pi = as_policy(pi, mdp)
    r = _reward_array(mdp, r)
    Q = np.empty((mdp.T, mdp.S, mdp.A))
    V = np.zeros((mdp.T + 1, mdp.S))
    for t in range(mdp.T - 1, -1, -1):
        Q[t] = r[t] + mdp.P @ V[t + 1]
        V[t] = np.einsum("sa,sa->s", pi[t], Q[t])
    return Q, V


def value(mdp: TabularMDP, pi, r=None) -> float:
    """J(pi) = E[sum_t r(s_t, a_t)] by dynamic programming."""
    _, V = q_values(mdp, pi, r)
    return float(mdp.init @ V[0])


def value_from_occupancy(mdp: TabularMDP, rho: np.ndarray, r=None) -> float:
    """J from a (T, S, A) occupancy: sum_{t,s,a} rho[t, s, a] r[t, s, a]."""
    return float(np.sum(rho * _reward_array(mdp, r)))


def optimal_policy(mdp: TabularMDP, r=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A deterministic optimal (T, S, A) policy by backward induction, with its Q (T, S, A) and
    V (T + 1, S). Ties go to the lowest action index."""
    r = _reward_array(mdp, r)
    Q = np.empty((mdp.T, mdp.S, mdp.A))
    V = np.zeros((mdp.T + 1, mdp.S))
    for t in range(mdp.T - 1, -1, -1):
        Q[t] = r[t] + mdp.P @ V[t + 1]
        V[t] = Q[t].max(axis=1)
    return deterministic_policy(Q.argmax(axis=2), mdp), Q, V


def _softmax(x: np.ndarray, axis: int = -1) -> np.ndarray:
    z = np.exp(x - x.max(axis=axis, keepdims=True))
    return z / z.sum(axis=axis, keepdims=True)


def soft_value_iteration(
    mdp: TabularMDP, alpha: float, r=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximum-entropy best response: argmax_pi J_r(pi) + alpha H(pi) (H = ``policy_entropy``).

    Backward recursion Q_t = r_t + P V_{t+1}, V_t = alpha log sum_a exp(Q_t / alpha),
    pi_t = softmax(Q_t / alpha). At alpha = 0 this is ``optimal_policy``.

    Returns:
        pi: (T, S, A), Q: (T, S, A) soft Q, V: (T + 1, S) soft V, so that
        J_r(pi) + alpha H(pi) = init @ V[0].
    """
    if not np.isfinite(alpha) or alpha < 0:
        raise ConfigError(f"alpha = {alpha}, expected a finite temperature >= 0")
    if alpha == 0:
        return optimal_policy(mdp, r)
    r = _reward_array(mdp, r)
    Q = np.empty((mdp.T, mdp.S, mdp.A))
    V = np.zeros((mdp.T + 1, mdp.S))
    for t in range(mdp.T - 1, -1, -1):
        Q[t] = r[t] + mdp.P @ V[t + 1]
        m = Q[t].max(axis=1)
        V[t] = m + alpha * np.log(np.exp((Q[t] - m[:, None]) / alpha).sum(axis=1))
    return _softmax(Q / alpha), Q, V


def state_entropy(pi: np.ndarray) -> np.ndarray:
    """(T, S) entropy of pi[t, s, :] in nats (0 log 0 = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.where(pi > 0, np.log(np.where(pi > 0, pi, 1.0)), 0.0)
    return -(pi * logs).sum(axis=-1)


def policy_entropy(mdp: TabularMDP, pi, weights: np.ndarray | None = None) -> float:
    """The policy entropy of Lemma 8: the causal entropy
    H(pi) = E_pi[sum_t -log pi_t(a_t | s_t)] = sum_t sum_s d^pi_t(s) H(pi_t(. | s)).

    It lies in [0, T ln|A|], inside the [0, T (ln|A| + ln|S|)] the proof of Lemma 8 uses.

    Args:
        weights: optional (T, S) state weights replacing d^pi, e.g. the expert's d^E for the
            off-policy game (see ``moma.tabular.solvers``).
    """
    pi = as_policy(pi, mdp)
    w = state_occupancy(mdp, pi) if weights is None else np.asarray(weights, dtype=np.float64)
    return float(np.sum(w * state_entropy(pi)))


# ---------------------------------------------------------------------------------------------
# Random instances (for tests and the Lemma 8 check)


def random_mdp(
    S: int, A: int, T: int, rng: np.random.Generator, concentration: float = 1.0
) -> TabularMDP:
    """A random MDP: Dirichlet(concentration) transitions, rewards uniform in [-1, 1], random init."""
    P = rng.dirichlet(np.full(S, concentration), size=(S, A))
    r = rng.uniform(-1.0, 1.0, size=(S, A))
    init = rng.dirichlet(np.ones(S))
    return TabularMDP(P=P, r=r, init=init, T=T, name=f"random(S={S}, A={A}, T={T})")


def random_policy(mdp: TabularMDP, rng: np.random.Generator, concentration: float = 1.0) -> np.ndarray:
    """A random non-stationary (T, S, A) policy with Dirichlet rows."""
    return rng.dirichlet(np.full(mdp.A, concentration), size=(mdp.T, mdp.S))
