"""Appendix E of the supplementary: more moment types, exactly.

E.1, mixed-moment value. Plug value moments into the reward payoff U_1. The PDL expands as

    J(pi_E) - J(pi) = sum_t (E_{rho^E_t} Q^pi_t - E_{rho^pi_t} Q^pi_t)      (Q moments)
                    + sum_t (E_{d^pi_t} V^pi_t - E_{d^E_t} V^pi_t)           (V moments)
                    <= sup_{f in F_Q u F_V} 2 sum_t (E_pi f - E_pi_E f)

and, with F_Q / 2T and F_V / 2T inside the per-step box [-1, 1] (Q_t depends on t, so this class
must be per-step), J(pi_E) - J(pi) <= 4 T^2 sup_f U_1(pi, f): Lemma 9. Lemma 10's Omega(eps T)
lower bound is the reward one ("verbatim"): ``moma.tabular.bounds.mixed_value_row`` measures both on UNICYCLE.

E.2, reward + Q moments with lookahead T' (equations 6 and 7). Write W_t(s, a) for the sum of
f over the T' steps t .. t+T'-1 plus g at step t+T' (terms past the horizon dropped), along a
rollout from (s, a) at t that follows pi (off-Q, equation 6) or pi_E (on-Q, equation 7). Then

    eq. 6:  U(pi; f, g) = (1/T) sum_t E_{s ~ d^E_t}  [E_{a ~ pi} W_t - E_{a ~ pi_E} W_t]
    eq. 7:  U(pi; f, g) = (1/T) sum_t E_{s ~ d^pi_t} [E_{a ~ pi} W^E_t - E_{a ~ pi_E} W^E_t]

and with f = -r, g = -Q^pi (eq. 6) or g = -Q^pi_E (eq. 7), W_t = -Q_t for every T', so
J(pi_E) - J(pi) = T U exactly (the supplementary writes a 1/T in front of the gap, which is its
normalisation slip: the identity needs T U). This is our reading of the equations' indices.

At T' = T (rewards only) equation 6 is solved backwards in time (PSDP, Bagnell et al. 2003):
from t = T - 1 down to 0, with pi_{t+1:} fixed, choose pi_t on the expert's states at t so that
the reward moments of the rest of the episode match the expert's: one LP per step (HiGHS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from moma.errors import ConfigError
from moma.tabular import constructions as C
from moma.tabular.mdp import (
    TabularMDP,
    as_policy,
    occupancy,
    q_values,
    state_occupancy,
    uniform_policy,
    value,
)
from moma.tabular.payoffs import (
    MomentClass,
    box_class,
    moment_vector,
    payoff_scale,
    sup_payoff,
)

# ---------------------------------------------------------------------------------------------
# E.1: mixed-moment value


def mixed_value_terms(mdp: TabularMDP, pi, pi_E) -> dict[str, float]:
    """The E.1 expansion of the gap, term by term.

    Returns:
        gap: J(pi_E) - J(pi).
        q_term, v_term: the Q- and V-moment sums above; q_term + v_term = gap.
        pair_bound: 2 max(|q_term|, |v_term|), the sup over F_Q u F_V = {+-Q^pi_t, +-V^pi_t}.
        lemma9_bound: 4 T^2 sup_f U_1(pi, f) over the per-step box [-1, 1].
    """
    pi, pi_E = as_policy(pi, mdp), as_policy(pi_E, mdp, "pi_E")
    Q, V = q_values(mdp, pi)
    rho, rho_E = occupancy(mdp, pi), occupancy(mdp, pi_E)
    d, d_E = rho.sum(-1), rho_E.sum(-1)
    q_term = float(np.sum((rho_E - rho) * Q))
    v_term = float(np.sum((d - d_E) * V[: mdp.T]))
    sup_u1 = sup_payoff(1, mdp, pi, pi_E, box_class(1.0, stationary=False))
    return {
        "gap": value(mdp, pi_E) - value(mdp, pi),
        "q_term": q_term,
        "v_term": v_term,
        "pair_bound": 2.0 * max(abs(q_term), abs(v_term)),
        "lemma9_bound": 4.0 * mdp.T**2 * sup_u1,
    }


# ---------------------------------------------------------------------------------------------
# E.2: reward + Q moments with lookahead T'


def _check_lookahead(T_prime: int) -> int:
    if isinstance(T_prime, bool) or not isinstance(T_prime, (int, np.integer)) or T_prime < 1:
        raise ConfigError(f"T_prime = {T_prime!r}, expected an integer lookahead >= 1")
    return int(T_prime)


def _moments(mdp, x, name):
    x = np.asarray(x, dtype=np.float64)
    if x.shape == (mdp.S, mdp.A):
        x = np.broadcast_to(x, (mdp.T, mdp.S, mdp.A))
    if x.shape != (mdp.T, mdp.S, mdp.A):
        raise ConfigError(f"{name} has shape {x.shape}, expected (S, A) or (T, S, A)")
    return x


def combined_moment_vectors(mdp: TabularMDP, pi, pi_E, T_prime: int, on_policy: bool = False):
    """(M_f, M_g), both (T, S, A), with the eq. 6 (or eq. 7 when on_policy) payoff equal to
    sum(M_f * f) + sum(M_g * g).

    For each t we push the signed start w_t(s) (pi_t(a|s) - pi_E,t(a|s)) / T (w = d^E for eq. 6,
    d^pi for eq. 7) forward under the rollout policy (pi for eq. 6, pi_E for eq. 7): its mass at
    steps t .. t+T'-1 weighs f, its mass at step t+T' weighs g.
    """
    T_prime = _check_lookahead(T_prime)
    pi, pi_E = as_policy(pi, mdp), as_policy(pi_E, mdp, "pi_E")
    roll = pi_E if on_policy else pi
    w = state_occupancy(mdp, pi if on_policy else pi_E)
    T = mdp.T
    M_f, M_g = np.zeros((T, mdp.S, mdp.A)), np.zeros((T, mdp.S, mdp.A))
    for t in range(T):
        nu = w[t][:, None] * (pi[t] - pi_E[t]) / T  # signed (S, A) mass at step t
        for tau in range(t, min(t + T_prime, T) + 1):
            if tau == T:
                break
            if tau == t + T_prime:
                M_g[tau] += nu
                break
            M_f[tau] += nu
            if tau + 1 < T:
                nu = np.einsum("sa,sap->p", nu, mdp.P)[:, None] * roll[tau + 1]
    return M_f, M_g


def combined_payoff(mdp: TabularMDP, pi, pi_E, f, g, T_prime: int, on_policy: bool = False) -> float:
    """Equation 6 (off-Q) or 7 (on-Q) payoff for reward moments f and Q moments g, each (S, A)
    or (T, S, A), computed from W_t directly (rollout values), independently of
    ``combined_moment_vectors``."""
    T_prime = _check_lookahead(T_prime)
    pi, pi_E = as_policy(pi, mdp), as_policy(pi_E, mdp, "pi_E")
    f, g = _moments(mdp, f, "f"), _moments(mdp, g, "g")
    roll = pi_E if on_policy else pi
    w = state_occupancy(mdp, pi if on_policy else pi_E)
    T, total = mdp.T, 0.0
    for t in range(T):
        end = min(t + T_prime, T)
        X = g[end] if end < T else np.zeros((mdp.S, mdp.A))  # the step after the window
        for tau in range(end - 1, t - 1, -1):
            # X holds step tau + 1's values of (s, a); the rollout picks a ~ roll[tau + 1]
            V_next = (roll[tau + 1] * X).sum(-1) if tau + 1 < T else np.zeros(mdp.S)
            X = f[tau] + mdp.P @ V_next
        total += float(np.sum(w[t][:, None] * (pi[t] - pi_E[t]) * X))
    return total / T


def combined_sup(mdp: TabularMDP, pi, pi_E, T_prime: int, f_cls: MomentClass,
                 g_cls: MomentClass, on_policy: bool = False) -> float:
    """sup over F_r x F_Q of the eq. 6 / 7 payoff: the two best responses add (box classes)."""
    from moma.tabular.payoffs import best_response

    M_f, M_g = combined_moment_vectors(mdp, pi, pi_E, T_prime, on_policy)
    return best_response(M_f, f_cls)[0] + best_response(M_g, g_cls)[0]


# ---------------------------------------------------------------------------------------------
# E.2: the backward-in-time, PSDP-style procedure


@dataclass(frozen=True)
class PSDPResult:
    """policy: (T, S, A), non-stationary; step_values: (T,) each step's LP optimum
    sup_{f in F_r} <m_t(pi_t), f> (see ``psdp_step_moments``); gap: J(pi_E) - J(policy)."""

    policy: np.ndarray
    step_values: np.ndarray
    gap: float


def _future_occupancy(mdp: TabularMDP, pi: np.ndarray, t: int, Z_next: np.ndarray) -> np.ndarray:
    """(S, A, S A) occupancy over steps t .. T-1, summed over steps, of a rollout that starts at
    (s, a) at step t and follows pi afterwards. Z_next: (S, S A), the same from states at t + 1."""
    S, A = mdp.S, mdp.A
    start = np.eye(S * A).reshape(S, A, S * A)
    return start + np.einsum("sap,pk->sak", mdp.P, Z_next)


def _state_future(mdp: TabularMDP, pi_t: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """(S, S A): the summed future occupancy from each state at step t, acting by pi_t."""
    return np.einsum("sa,sak->sk", pi_t, nu)


def psdp_step_moments(mdp: TabularMDP, pi, pi_E) -> np.ndarray:
    """(T, S, A) m_t for a given pi: the reward-moment mismatch at step t,
    m_t = (1/T) sum_{s, a} d^E_t(s) (pi_t(a|s) - pi_E,t(a|s)) nu_{t, s, a}, where nu_{t, s, a} is
    the summed occupancy of steps t .. T-1 after taking a in s at t and following pi.
    By the PDL, J(pi_E) - J(pi) = -T sum_t <m_t, r> <= T sum_t sup_f <m_t, f> when -r is in F_r."""
    pi, pi_E = as_policy(pi, mdp), as_policy(pi_E, mdp, "pi_E")
    d_E = state_occupancy(mdp, pi_E)
    S, A, T = mdp.S, mdp.A, mdp.T
    m = np.zeros((T, S, A))
    Z = np.zeros((S, S * A))
    for t in range(T - 1, -1, -1):
        nu = _future_occupancy(mdp, pi, t, Z)
        m[t] = np.einsum("s,sa,sak->k", d_E[t], pi[t] - pi_E[t], nu).reshape(S, A) / T
        Z = _state_future(mdp, pi[t], nu)
    return m


def psdp(mdp: TabularMDP, pi_E, cls: MomentClass | None = None) -> PSDPResult:
    """Backward-in-time reward-moment matching (E.2, PSDP-style), each step an exact LP.

    For t = T-1 down to 0: with pi_{t+1:} fixed, choose pi_t(. | s) at the expert's states
    (d^E_t(s) > 0) to minimise sup_{f in F_r} <m_t(pi_t), f> = c ||G m_t||_1, the class's L1 form
    (``MomentClass.l1_form``: G the identity and c = B for the box class, G = phi^T for a linear
    class with 'box' on w). Unvisited states keep the uniform policy. The result is
    non-stationary even when pi_E is not.

    Args:
        cls: the reward-moment class F_r, stationary (rewards are): default box [-1, 1].
    """
    pi_E = as_policy(pi_E, mdp, "pi_E")
    cls = box_class(1.0, stationary=True) if cls is None else cls
    if not cls.stationary:
        raise ConfigError("psdp matches stationary reward moments: pass a stationary class")
    S, A, T = mdp.S, mdp.A, mdp.T
    (G,), scale = cls.l1_form(1, S, A)  # G: (K, S A), one step's L1 form
    d_E = state_occupancy(mdp, pi_E)
    pi = uniform_policy(mdp)
    values = np.zeros(T)
    Z = np.zeros((S, S * A))
    for t in range(T - 1, -1, -1):
        nu = _future_occupancy(mdp, pi, t, Z)  # depends on pi_{t+1:} only
        states = np.flatnonzero(d_E[t] > 1e-15)
        # m_t = sum_{s in states, a} d^E(s) (x_{s,a} - pi_E(a|s)) nu_{s,a} / T, linear in x
        Dx = np.concatenate([d_E[t, s] * nu[s].T / T for s in states], axis=1)  # (S A, n A)
        m0 = np.einsum("s,sa,sak->k", d_E[t, states], pi_E[t, states], nu[states]) / T
        x = _min_l1_lp(G @ Dx, G @ m0, len(states), A)
        pi[t, states] = x.reshape(len(states), A)
        values[t] = scale * np.abs(G @ (Dx @ x - m0)).sum()
        Z = _state_future(mdp, pi[t], nu)
    return PSDPResult(pi, values, value(mdp, pi_E) - value(mdp, pi))


def _min_l1_lp(D: np.ndarray, m0: np.ndarray, n_states: int, A: int) -> np.ndarray:
    """argmin_x ||D x - m0||_1 over x made of n_states probability vectors of length A (HiGHS)."""
    K, n = D.shape
    I = np.eye(K)
    A_ub = np.block([[D, -I], [-D, -I]])
    b_ub = np.concatenate([m0, -m0])
    A_eq = np.hstack([np.kron(np.eye(n_states), np.ones((1, A))), np.zeros((n_states, K))])
    res = linprog(np.concatenate([np.zeros(n), np.ones(K)]), A_ub=A_ub, b_ub=b_ub, A_eq=A_eq,
                  b_eq=np.ones(n_states), bounds=(0, None), method="highs")
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on a PSDP step: {res.message}")
    x = np.clip(res.x[:n], 0.0, None).reshape(n_states, A)
    return (x / x.sum(-1, keepdims=True)).ravel()


def offq_solution(mdp: TabularMDP, pi_E, cls: MomentClass | None = None) -> tuple[np.ndarray, float]:
    """argmin_pi sup_{f in F_Q} U_2(pi, f), exactly: one LP over pi at the expert's states
    (unvisited states keep the uniform policy). Returns (policy (T, S, A), its sup U_2)."""
    pi_E = as_policy(pi_E, mdp, "pi_E")
    cls = box_class(float(mdp.T)) if cls is None else cls
    S, A, T = mdp.S, mdp.A, mdp.T
    G, _ = cls.l1_operator(T, S, A)  # the LP below minimises the L1 norm: c does not matter
    d_E = state_occupancy(mdp, pi_E)
    visited = [(t, s) for t in range(T) for s in range(S) if d_E[t, s] > 1e-15]
    # M_2[t, s, a] = d^E_t(s) (x_{t,s,a} - pi_E(a|s)) / T: a diagonal map of x
    n = len(visited) * A
    D = sp.lil_matrix((T * S * A, n))
    m0 = np.zeros(T * S * A)
    for i, (t, s) in enumerate(visited):
        for a in range(A):
            row = (t * S + s) * A + a
            D[row, i * A + a] = d_E[t, s] / T
            m0[row] = d_E[t, s] * pi_E[t, s, a] / T
    D = D.tocsr()
    Dg, mg = (G @ cls.fold_steps(D, T, S, A)).toarray(), G @ cls.fold_steps(m0, T, S, A)
    x = _min_l1_lp(Dg, mg, len(visited), A).reshape(len(visited), A)
    pi = uniform_policy(mdp)
    for i, (t, s) in enumerate(visited):
        pi[t, s] = x[i]
    return pi, sup_payoff(2, mdp, pi, pi_E, cls)


def compare_psdp_offq(mdp: TabularMDP, pi_E, reward_cls: MomentClass | None = None,
                      q_cls: MomentClass | None = None) -> dict[str, float]:
    """Solve the PSDP expansion and the off-Q game exactly and set their numbers side by side:
    gaps, the PSDP bound T sum_t step_values, each policy's sup U_2 under the full Q box, and
    how far each departs from pi_E on the expert's states."""
    pi_E = as_policy(pi_E, mdp, "pi_E")
    res = psdp(mdp, pi_E, reward_cls)
    pi_q, sup_q = offq_solution(mdp, pi_E, q_cls)
    full = box_class(float(mdp.T))
    return {
        "psdp_gap": res.gap,
        "psdp_bound": float(mdp.T * res.step_values.sum()),
        "psdp_sup_u2": sup_payoff(2, mdp, res.policy, pi_E, full),
        "psdp_departure": float(np.abs(moment_vector(2, mdp, res.policy, pi_E)).sum() * mdp.T),
        "offq_gap": value(mdp, pi_E) - value(mdp, pi_q),
        "offq_sup_u2": sup_q,
        "offq_departure": float(np.abs(moment_vector(2, mdp, pi_q, pi_E)).sum() * mdp.T),
    }
