"""The MDPs behind the lower bounds of Table 1, each with its expert.

State and action indices are 0-based; the docstrings use the supplementary's names. Costs are
stored as negative rewards (``TabularMDP.from_costs``).

- ``unicycle``: Lemma 7 (supplementary A.1, Figure 6). On-Q matching loses Omega(eps T^2).
- ``reward_gap_mdp``: one state, a wrong action costs 1. Every kind of matching loses
  Theta(eps T) here, the lower bound for reward moments (and Lemma 10's, "verbatim").
- ``off_q_trap``: three states; one wrong action leaves the expert's support, and from there the
  learner, never watched by U_2, walks into an absorbing trap. Off-Q loses Theta(eps T^2).
- ``recoverable_mdp``: an H-recoverable chain. The expert recovers from a mistake in H steps,
  so on-Q matching loses O(eps H T); a learner may instead stay off the expert's support, which
  U_2 never sees, so off-Q matching still loses Theta(eps T^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from moma.errors import ConfigError
from moma.tabular.mdp import TabularMDP, as_policy, deterministic_policy, state_occupancy


@dataclass(frozen=True)
class Construction:
    """An MDP, its expert (T, S, A) and a one-line description."""

    mdp: TabularMDP
    expert: np.ndarray
    note: str

    @property
    def name(self) -> str:
        return self.mdp.name


def _check_T(T: int) -> None:
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 2:
        raise ConfigError(f"T = {T!r}, expected an integer horizon >= 2")


def unicycle(T: int) -> Construction:
    """UNICYCLE (Lemma 7): s_1 (index 0) and s_2 (index 1), cost c(s, a) = 1[s = s_2].

    In s_1, a_1 stays and a_2 moves to s_2, which is absorbing. s_2 has "only one action": both
    action indices behave identically there, so no classification error is possible in s_2.
    The expert always takes a_1 and stays in s_1 at cost 0.
    """
    _check_T(T)
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = 1.0  # s_1, a_1 -> s_1
    P[0, 1, 1] = 1.0  # s_1, a_2 -> s_2
    P[1, :, 1] = 1.0  # s_2 is absorbing whatever the action
    c = np.array([[0.0, 0.0], [1.0, 1.0]])
    mdp = TabularMDP.from_costs(P, c, init=[1.0, 0.0], T=T, name="UNICYCLE")
    return Construction(mdp, deterministic_policy(np.zeros(2, dtype=int), mdp),
                        "Lemma 7: s_2 is absorbing, the expert stays in s_1")


def unicycle_learner(T: int, eps: float) -> np.ndarray:
    """The learner of Lemma 7: a_2 with probability eps in s_1, the expert's action in s_2."""
    if not 0 <= eps <= 1:
        raise ConfigError(f"eps = {eps}, expected a probability in [0, 1]")
    mdp = unicycle(T).mdp
    return as_policy(np.array([[1 - eps, eps], [1.0, 0.0]]), mdp)


def unicycle_gap(T: int, eps: float) -> float:
    """Lemma 7's closed form: J(pi_E) - J(pi) = sum_{t=1}^T eps (1 - eps)^(t-1) (T - t).

    The learner leaves s_1 at step t with probability eps (1 - eps)^(t-1) and then pays 1 at each
    of the T - t remaining steps.
    """
    t = np.arange(1, T + 1)
    return float(np.sum(eps * (1 - eps) ** (t - 1) * (T - t)))


def classification_error(mdp: TabularMDP, pi, pi_E) -> np.ndarray:
    """(T, S) total-variation distance between pi_t(. | s) and pi_E,t(. | s) over *distinct*
    actions: actions with identical transitions and rewards at s count as one (so UNICYCLE's s_2
    has a single action, as Lemma 7 says)."""
    pi, pi_E = as_policy(pi, mdp), as_policy(pi_E, mdp, "pi_E")
    err = np.zeros((mdp.T, mdp.S))
    for s in range(mdp.S):
        # group actions with the same (P[s, a], r[s, a])
        keys = [tuple(np.round(np.append(mdp.P[s, a], mdp.r[s, a]), 12)) for a in range(mdp.A)]
        groups = [np.array([a for a in range(mdp.A) if keys[a] == k]) for k in dict.fromkeys(keys)]
        for g in groups:
            err[:, s] += np.abs(pi[:, s, g].sum(-1) - pi_E[:, s, g].sum(-1))
    return err / 2.0


def on_policy_error(mdp: TabularMDP, pi, pi_E) -> float:
    """The learner's classification error on its own state distribution: the largest
    ``classification_error`` over the (t, s) that pi visits."""
    d = state_occupancy(mdp, pi)
    err = classification_error(mdp, pi, pi_E)
    return float(err[d > 0].max())


def reward_gap_mdp(T: int) -> Construction:
    """One state, two actions: a_0 costs 0, a_1 costs 1; the expert always takes a_0.

    Dynamics cannot compound anything, so a learner that errs with probability eps loses eps T
    under every moment class: the Omega(eps T) lower bound of reward moments.
    """
    _check_T(T)
    P = np.ones((1, 2, 1))
    c = np.array([[0.0, 1.0]])
    mdp = TabularMDP.from_costs(P, c, init=[1.0], T=T, name="one-state")
    return Construction(mdp, deterministic_policy(np.zeros(1, dtype=int), mdp),
                        "one state, a wrong action costs 1")


def off_q_trap(T: int) -> Construction:
    """Three states: s_0 (the expert's), s_1 (an exit) and s_2 (an absorbing trap).

    s_0: a_0 stays, a_1 goes to s_1. s_1: a_0 returns to s_0, a_1 falls into s_2. s_2: absorbing.
    Cost 1 in s_1 and s_2. The expert takes a_0 everywhere and so never leaves s_0: U_2 only
    checks pi at s_0, so a learner may take a_1 in s_1 and never return.
    """
    _check_T(T)
    P = np.zeros((3, 2, 3))
    P[0, 0, 0] = P[0, 1, 1] = 1.0
    P[1, 0, 0] = P[1, 1, 2] = 1.0
    P[2, :, 2] = 1.0
    c = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    mdp = TabularMDP.from_costs(P, c, init=[1.0, 0.0, 0.0], T=T, name="off-Q trap")
    return Construction(mdp, deterministic_policy(np.zeros(3, dtype=int), mdp),
                        "a wrong action leaves the expert's support into a trap")


def recoverable_mdp(T: int, H: int = 2) -> Construction:
    """An H-recoverable MDP: s_0 and a detour of H costly states b_1 .. b_H (indices 1 .. H).

    s_0: a_0 stays, a_1 enters b_1. b_k: a_0 moves on (b_H back to s_0), a_1 stays in b_k.
    Cost 1 in every b_k. The expert takes a_0 everywhere: a wrong action in s_0 costs it H
    (the detour), one in b_k costs 1, so max_a Q^E - min_a Q^E = H (for T > H) and (pi_E, F_QE)
    is H-recoverable. A learner that keeps taking a_1 in b_k never returns.
    """
    _check_T(T)
    if isinstance(H, bool) or not isinstance(H, (int, np.integer)) or H < 1:
        raise ConfigError(f"H = {H!r}, expected an integer recovery length >= 1")
    S = H + 1
    P = np.zeros((S, 2, S))
    P[0, 0, 0] = P[0, 1, 1] = 1.0
    for k in range(1, S):
        P[k, 0, (k + 1) % S] = 1.0  # b_H -> s_0
        P[k, 1, k] = 1.0
    c = np.zeros((S, 2))
    c[1:] = 1.0
    mdp = TabularMDP.from_costs(P, c, init=np.eye(S)[0], T=T, name=f"recoverable (H={H})")
    return Construction(mdp, deterministic_policy(np.zeros(S, dtype=int), mdp),
                        f"the expert recovers from a mistake in {H} steps")
