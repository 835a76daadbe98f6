"""The game solvers of Theorem 1 (supplementary A.3), exact in the tabular case.

Both solve min_pi max_{f in F} U_j(pi, f) for a target delta and return the learner's half.
The game's value is 0 (pi_E is in Pi), so a policy's equilibrium gap is sup_f U_j(pi, f), which
we compute exactly at every iteration (``payoffs.best_response``).

- ``solve_primal``: the policy player runs multiplicative weights at every (t, s) on the losses
  Q_t^{pi_k}(s, .) of the cost that f_k induces (the MDP-E / policy-mirror-descent scheme: by the
  PDL its regret against pi_E splits into per-state expert problems weighted by d^E, so it is
  no-regret); f_k best-responds. Returns the best iterate (step 4 of the primal procedure).
- ``solve_dual``: f runs projected gradient ascent (a backtracking step by default, Theorem 1's
  fixed anytime schedule for a given ``lr``); the policy best-responds to
  U_j(pi, f_k) - alpha H(pi) by soft value iteration. Returns argmin_pi U_j(pi, f) - alpha H(pi)
  (step 4 of the dual procedure; f the iterate, or f_bar for a fixed step) with alpha and
  delta' from ``theorem1_parameters``.

Both warn (``NotReachedWarning``) when they stop at max_iter with sup_f U_j above delta.

The entropy H. For U_1 and U_3, H is the causal entropy of ``mdp.policy_entropy`` (what soft value
iteration maximises). U_2 only sees pi on the expert's states, so its regulariser is the causal
entropy measured on d^E (``policy_entropy(weights=d^E)``); its best response is a softmax at every
(t, s). Both lie in [0, T ln|A|], inside the [0, T (ln|A| + ln|S|)] that Lemma 8 uses.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from moma.errors import ConfigError
from moma.tabular.mdp import (
    TabularMDP,
    _softmax,
    as_policy,
    policy_entropy,
    q_values,
    soft_value_iteration,
    state_occupancy,
    uniform_policy,
)
from moma.tabular.payoffs import (
    MomentClass,
    best_response,
    check_moment,
    default_class,
    moment_vector,
)


@dataclass(frozen=True)
class SolverResult:
    """What a game solver returns.

    Attributes:
        policy: (T, S, A) the learner's half of the equilibrium.
        gaps: (n_iter,) sup_f U_j(pi, f) of the policy the solver would return at each iteration
            (primal: that iteration's pi_k; dual: argmin_pi U_j(pi, f) - alpha H(pi) with f the
            iterate f_k for the default step, the average f_bar_k for a fixed lr).
        best_gap: sup_f U_j(policy, f), exact.
        n_iter: iterations run.
        delta: the target.
        reached: best_gap <= delta.
        alpha: entropy temperature (0 for the primal solver).
        delta_prime: the regularised-game accuracy Theorem 1 asks for (dual only, else nan).
        reg_gaps: (n_iter,) dual only: duality gap of (pi_hat_k, f) in the regularised game
            U_j - alpha H, i.e. sup_f' U_j(pi_hat_k, f') - U_j(pi_hat_k, f), f as for ``gaps``.
        f: (T, S, A) the last best response (primal), or the dual's f (f_k or f_bar_k) whose
            policy had the smallest gap.
    """

    policy: np.ndarray
    gaps: np.ndarray
    best_gap: float
    n_iter: int
    delta: float
    reached: bool
    alpha: float = 0.0
    delta_prime: float = float("nan")
    reg_gaps: np.ndarray | None = None
    f: np.ndarray | None = None


def q_range(j: int, cls: MomentClass) -> float:
    """Q_M of Lemma 8: max minus min Q-value of the cost f induces on the learner.

    U_1 charges f / T per step and U_2 charges f_t / T at each expert state: over T steps
    the Q-values lie in [-B, B], range 2B. U_3 charges (f - E_{pi_E} f) / T, in [-2B/T, 2B/T]:
    range 4B. (For a linear class B bounds w, not f, so this is an upper bound only for the box.)
    """
    j = check_moment(j)
    return (4.0 if j == 3 else 2.0) * cls.bound


def theorem1_parameters(delta: float, mdp: TabularMDP, q_max: float) -> tuple[float, float]:
    """alpha and delta' of the dual case of Theorem 1 (end of supplementary A.3):
    alpha = delta / (2 T (ln|A| + ln|S|)),  delta' = delta^2 alpha / (32 Q_M^2)."""
    if not np.isfinite(delta) or delta <= 0:
        raise ConfigError(f"delta = {delta}, expected a target > 0")
    log_size = np.log(mdp.A) + np.log(mdp.S)
    if log_size <= 0:
        raise ConfigError("the dual solver needs |S| |A| >= 2 (ln|A| + ln|S| > 0)")
    alpha = delta / (2.0 * mdp.T * log_size)
    return float(alpha), float(delta**2 * alpha / (32.0 * q_max**2))


def learner_cost(j: int, mdp: TabularMDP, pi_E: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(T, S, A) per-step cost c with U_j(pi, f) = E_pi[sum_t c_t(s_t, a_t)] + const (j = 1, 3),
    or the coefficient of pi_t(a|s) at each expert state (j = 2, no dynamics: U_2 does not
    depend on where pi goes)."""
    if j == 3:
        # f_t(s, a) - E_{a' ~ pi_E,t(s)} f_t(s, a'): the on-policy Q payoff's integrand
        return (f - (pi_E * f).sum(-1, keepdims=True)) / mdp.T
    return f / mdp.T


def regularised_response(j: int, mdp: TabularMDP, pi_E: np.ndarray, f: np.ndarray,
                         alpha: float) -> np.ndarray:
    """argmin_pi U_j(pi, f) - alpha H_j(pi), exactly (see the module docstring for H_j)."""
    c = learner_cost(j, mdp, pi_E, f)
    if j == 2:
        # per (t, s): min <pi, c> - alpha H(pi) -> softmax(-c / alpha); at alpha = 0 the argmin
        if alpha == 0:
            pi = np.zeros_like(c)
            np.put_along_axis(pi, c.argmin(-1)[..., None], 1.0, axis=-1)
            return pi
        return _softmax(-c / alpha)
    return soft_value_iteration(mdp, alpha, r=-c)[0]


def regularised_entropy(j: int, mdp: TabularMDP, pi: np.ndarray, pi_E: np.ndarray) -> float:
    """H_j(pi): causal entropy, on d^E for the off-policy game j = 2."""
    if j == 2:
        return policy_entropy(mdp, pi, weights=state_occupancy(mdp, pi_E))
    return policy_entropy(mdp, pi)


def _policy_losses(j: int, mdp: TabularMDP, pi: np.ndarray, pi_E: np.ndarray,
                   f: np.ndarray) -> np.ndarray:
    """(T, S, A) losses for the per-(t, s) experts of the primal policy player."""
    c = learner_cost(j, mdp, pi_E, f)
    if j == 2:
        return c
    Q, _ = q_values(mdp, pi, r=c)  # Q_t^{pi}(s, a) of the cost c
    return Q


def solve_primal(
    j: int,
    mdp: TabularMDP,
    pi_E,
    delta: float,
    cls: MomentClass | None = None,
    max_iter: int = 2000,
    lr: float = 1.0,
) -> SolverResult:
    """Primal case of Theorem 1: no-regret policy player, best-responding f, best iterate.

    Args:
        j: 1 (reward), 2 (off-Q) or 3 (on-Q) moments.
        delta: target for sup_f U_j(pi_hat, f); stops as soon as an iterate reaches it.
        cls: the moment class (``default_class(j)`` when None).
        max_iter: iteration cap N.
        lr: scale of the multiplicative-weights step eta_k = lr sqrt(8 ln|A| / k) / L, with L
            the losses' range (the anytime Hedge rate).
    """
    j = check_moment(j)
    pi_E = as_policy(pi_E, mdp, "pi_E")
    cls = default_class(j, mdp) if cls is None else cls
    loss_range = q_range(j, cls) / (mdp.T if j == 2 else 1.0)
    pi = uniform_policy(mdp)
    log_pi = np.log(pi)
    gaps, best, best_pi, f = [], np.inf, pi, None
    for k in range(1, max_iter + 1):
        gap, f = best_response(moment_vector(j, mdp, pi, pi_E), cls)
        gaps.append(gap)
        if gap < best:
            best, best_pi = gap, pi
        if best <= delta:
            break
        eta = lr * np.sqrt(8.0 * np.log(max(mdp.A, 2)) / k) / loss_range
        log_pi = log_pi - eta * _policy_losses(j, mdp, pi, pi_E, f)
        log_pi -= log_pi.max(-1, keepdims=True)
        pi = _softmax(log_pi)
    res = SolverResult(
        policy=best_pi, gaps=np.array(gaps), best_gap=float(best), n_iter=len(gaps),
        delta=delta, reached=bool(best <= delta), f=f,
    )
    if not res.reached:
        _warn_not_reached(f"solve_primal(j={j})", res, "a larger max_iter or another lr")
    return res


def solve_dual(
    j: int,
    mdp: TabularMDP,
    pi_E,
    delta: float,
    cls: MomentClass | None = None,
    max_iter: int = 2000,
    lr: float | None = None,
    alpha: float | None = None,
) -> SolverResult:
    """Dual case of Theorem 1: no-regret f player against an entropy-regularised best response.

    Against a soft best response pi(f) = argmin U_j(pi, f) - alpha H(pi) the f player does
    gradient ascent on the concave regularised dual g(f) = min_pi U_j(pi, f) - alpha H(pi), whose
    gradient is M_j(pi(f)) (Danskin) and is (1 / (alpha T^2))-Lipschitz per step (pi(f) is a
    softmax of -f / (alpha T)). f (or w for a linear class: the class's parameters) moves by
    projected gradient ascent, x_{k+1} = Proj_F(x_k + eta_k grad_x U_j(pi(f_k), f_k)), with one
    of two steps:

    - ``lr=None`` (the default): a backtracking step. It starts at eta_0 below, doubles after
      every accepted step and halves until g rises at least as much as its quadratic model
      promises (the Armijo test for an L-smooth g, computed exactly). g's maximiser is the
      regularised equilibrium, whose policy has sup_f U_j <= alpha T (ln|A| + ln|S|) <= delta / 2
      (Lemma 8), so the candidate pi_hat_k = pi(f_k) reaches delta. ``SolverResult.f`` is f_k.
    - a number ``lr``: Theorem 1's no-regret schedule eta_k = eta_0 / sqrt(k) with
      eta_0 = 10 lr alpha T^2 (over T for a stationary class, whose gradient sums T steps; over
      max ||phi||^2 for a linear class: ``MomentClass.dual_step``), against the average:
      pi_hat_k = argmin U_j(pi, f_bar_k) - alpha H(pi) (step 4 of the dual procedure), and
      ``SolverResult.f`` is f_bar_k. A fixed step suits no horizon and payoff at once: on some
      MDPs lr = 1 needs thousands of iterations where lr = 5 needs a few, on others lr = 5
      bounces between the class's faces and never reaches delta.

    Both stop when sup_f U_j(pi_hat_k, f) <= delta (checked exactly) or when the pair is a
    delta'-approximate equilibrium of the regularised game, which by Theorem 1 implies it, and
    both warn (``NotReachedWarning``) when max_iter ends the run first.

    Args:
        lr: None for the backtracking step, else the scale of the fixed anytime schedule.
        alpha: temperature; defaults to Theorem 1's delta / (2 T (ln|A| + ln|S|)).
    """
    j = check_moment(j)
    pi_E = as_policy(pi_E, mdp, "pi_E")
    cls = default_class(j, mdp) if cls is None else cls
    theorem_alpha, delta_prime = theorem1_parameters(delta, mdp, q_range(j, cls))
    alpha = theorem_alpha if alpha is None else float(alpha)
    if not alpha > 0:
        raise ConfigError(f"alpha = {alpha}, the dual solver needs a temperature > 0")
    if lr is None:
        res = _dual_backtracking(j, mdp, pi_E, delta, cls, max_iter, alpha, delta_prime)
    else:
        res = _dual_anytime(j, mdp, pi_E, delta, cls, max_iter, float(lr), alpha, delta_prime)
    if not res.reached:
        hint = ("a larger max_iter or a fixed step lr (e.g. lr=5)" if lr is None else
                "the default backtracking step (lr=None) or a larger max_iter")
        _warn_not_reached(f"solve_dual(j={j})", res, hint)
    return res


def _dual_anytime(j, mdp, pi_E, delta, cls, max_iter, lr, alpha, delta_prime) -> SolverResult:
    """The fixed schedule eta_0 / sqrt(k), candidates from f_bar (see ``solve_dual``)."""
    T, S, A = mdp.T, mdp.S, mdp.A
    eta0 = cls.dual_step(10.0 * lr * alpha * T**2, T)
    x = cls.initial_params(T, S, A)
    x_sum = np.zeros_like(x)
    gaps, reg_gaps = [], []
    best, best_pi, best_fbar = np.inf, None, None
    for k in range(1, max_iter + 1):
        pi_k = regularised_response(j, mdp, pi_E, cls.to_moment(x, T), alpha)
        x_sum += x
        f_bar = cls.to_moment(x_sum / k, T)
        pi_hat = regularised_response(j, mdp, pi_E, f_bar, alpha)
        M_hat = moment_vector(j, mdp, pi_hat, pi_E)
        gap = best_response(M_hat, cls)[0]
        gaps.append(gap)
        reg_gaps.append(gap - float(np.sum(M_hat * f_bar)))
        if gap < best:
            best, best_pi, best_fbar = gap, pi_hat, f_bar
        if gap <= delta or reg_gaps[-1] <= delta_prime:
            break
        x = cls.project(x + eta0 / np.sqrt(k) * cls.gradient(moment_vector(j, mdp, pi_k, pi_E)))
    # Step 4 returns argmin_pi U_j(pi, f_bar) - alpha H(pi); we keep the f_bar whose minimiser
    # had the smallest exact gap (the last one unless we hit max_iter).
    return SolverResult(
        policy=best_pi, gaps=np.array(gaps), best_gap=float(best), n_iter=len(gaps),
        delta=delta, reached=bool(best <= delta), alpha=alpha, delta_prime=delta_prime,
        reg_gaps=np.array(reg_gaps), f=np.array(best_fbar),
    )


_MAX_HALVINGS = 60  # 2^-60: the step has underflowed long before; accept and go on


def _dual_backtracking(j, mdp, pi_E, delta, cls, max_iter, alpha, delta_prime) -> SolverResult:
    """Projected gradient ascent on the regularised dual, Armijo step (see ``solve_dual``)."""
    T, S, A = mdp.T, mdp.S, mdp.A

    def evaluate(x):
        """f(x), pi(f), M_j(pi) and g(x) = U_j(pi, f) - alpha H_j(pi), all exact."""
        f = cls.to_moment(x, T)
        pi = regularised_response(j, mdp, pi_E, f, alpha)
        M = moment_vector(j, mdp, pi, pi_E)
        return f, pi, M, float(np.sum(M * f)) - alpha * regularised_entropy(j, mdp, pi, pi_E)

    eta = cls.dual_step(10.0 * alpha * T**2, T)  # the fixed schedule's first step at lr = 1
    x = cls.initial_params(T, S, A)
    f, pi, M, g = evaluate(x)
    gaps, reg_gaps = [], []
    best, best_pi, best_f = np.inf, None, None
    for k in range(1, max_iter + 1):
        gap = best_response(M, cls)[0]
        gaps.append(gap)
        reg_gaps.append(gap - float(np.sum(M * f)))
        if gap < best:
            best, best_pi, best_f = gap, pi, f
        if gap <= delta or reg_gaps[-1] <= delta_prime or k == max_iter:
            break
        grad = cls.gradient(M)
        for _ in range(_MAX_HALVINGS):
            x_new = cls.project(x + eta * grad)
            dx = x_new - x
            new = evaluate(x_new)
            # g concave and L-smooth: any eta <= 1 / L passes; rounding gets a relative slack
            promised = float(np.sum(grad * dx)) - float(np.sum(dx * dx)) / (2.0 * eta)
            if new[3] >= g + promised - 1e-12 * max(1.0, abs(g)):
                break
            eta /= 2.0
        x, (f, pi, M, g) = x_new, new
        eta *= 2.0
    return SolverResult(
        policy=best_pi, gaps=np.array(gaps), best_gap=float(best), n_iter=len(gaps),
        delta=delta, reached=bool(best <= delta), alpha=alpha, delta_prime=delta_prime,
        reg_gaps=np.array(reg_gaps), f=np.array(best_f),
    )


class NotReachedWarning(RuntimeWarning):
    """A game solver used up max_iter before sup_f U_j of its policy reached delta."""


def _warn_not_reached(name: str, res: SolverResult, hint: str) -> None:
    warnings.warn(
        f"{name} did not reach delta = {res.delta:g} in {res.n_iter} iterations: its best "
        f"sup_f U_j is {res.best_gap:.4g} (SolverResult.reached is False). Try {hint}.",
        NotReachedWarning, stacklevel=3,
    )
