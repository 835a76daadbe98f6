"""The bounds experiment: the largest imitation gap of learners that match moments to eps.

For a moment class F with payoff scale k = 2B (``payoffs.payoff_scale``), pi <- Psi{eps}(U_j)
means sup_f U_j(pi, f) <= k eps (the docs' Concepts page). We compute

    worst_gap(eps) = max { J(pi_E) - J(pi) : sup_{f in F} U_j(pi, f) <= k eps }

over all non-stationary stochastic policies, on the constructions of ``constructions.py``:

- reward (U_1) and on-Q (U_3): sup_f U_j is B ||M_j||_1 and M_j is *linear in the occupancy*
  rho (M_3[t, s, a] = (rho_t(s, a) - (sum_a' rho_t(s, a')) pi_E(a|s)) / T), and so is the gap:
  an exact LP over the occupancy polytope (HiGHS). Any feasible rho is some policy's occupancy.
- off-Q (U_2): M_2 depends on pi at the expert's states, not on rho, and the maximisation is
  not convex. We search a family of stochastic policies: pi_E on the expert's support, the worst
  action (by DP) off it, and on the support either one deviation (t, s, a) of the largest
  probability the budget allows, or the same deviation rate toward the locally worst action at
  every (t, s). This is a lower estimate of the worst gap, which is what a lower bound needs.

Each gap is compared with the Table 1 upper bound T k eps, which holds because -r, -Q^pi_t and
-Q^E_t (up to a per-state shift, which U_3 ignores) lie in the classes (PDL), and log-log slopes
in T are fitted and printed beside Table 1. Everything is computed, nothing is tabulated.
"""

from __future__ import annotations

import dataclasses
import pathlib
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from moma.errors import ConfigError
from moma.tabular import constructions as C
from moma.tabular.mdp import (
    TabularMDP,
    as_policy,
    occupancy,
    random_mdp,
    random_policy,
    state_occupancy,
    value,
)
from moma.tabular.payoffs import (
    MOMENT_NAMES,
    MomentClass,
    box_class,
    check_moment,
    payoff_scale,
    recoverability,
    sup_payoff,
)

# ---------------------------------------------------------------------------------------------
# Worst gaps


@dataclass(frozen=True)
class WorstGap:
    """The worst learner found: its gap, its policy (T, S, A), its exact sup_f U_j, and how."""

    gap: float
    policy: np.ndarray
    sup_u: float
    method: str


def _moment_operator(j: int, mdp: TabularMDP, pi_E: np.ndarray, cls: MomentClass):
    """(L, m0, c) with M_j = L rho - m0 flattened, then folded onto the class's time rows and
    mapped by its L1 form (``MomentClass.l1_form``), so that sup_f U_j = c ||L rho - m0||_1."""
    T, S, A = mdp.T, mdp.S, mdp.A
    n = T * S * A
    if j == 1:
        L = sp.identity(n, format="csr") / T
        m0 = occupancy(mdp, pi_E).ravel() / T
    else:
        # per (t, s) block: I - pi_E(. | s) 1^T, acting on rho_t(s, .)
        blocks = [np.eye(A) - np.outer(pi_E[t, s], np.ones(A)) for t in range(T) for s in range(S)]
        L = sp.block_diag(blocks, format="csr") / T
        m0 = np.zeros(n)
    G, scale = cls.l1_operator(T, S, A)
    L, m0 = cls.fold_steps(L, T, S, A), cls.fold_steps(m0, T, S, A)
    L, m0 = G @ L, G @ m0
    return sp.csr_matrix(L), np.asarray(m0), scale


def _flow_constraints(mdp: TabularMDP):
    """A_eq rho = b_eq: rho's step-0 state marginal is init and each later one is P of the last."""
    T, S, A = mdp.T, mdp.S, mdp.A
    marg = sp.kron(sp.identity(S), np.ones((1, A)))  # (S, S A): state marginal of rho_t
    push = sp.csr_matrix(mdp.P.reshape(S * A, S).T)  # (S, S A): next-state distribution
    # row block t: marg rho_t - push rho_{t-1} (t >= 1), i.e. I_T (x) marg - subdiag_T (x) push
    A_eq = sp.kron(sp.identity(T), marg) - sp.kron(sp.eye(T, k=-1), push)
    b = np.concatenate([mdp.init, np.zeros(S * (T - 1))])
    return sp.csr_matrix(A_eq), b


def policy_from_occupancy(mdp: TabularMDP, rho: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """(T, S, A) pi = rho / d where d > 0, ``fallback`` (T, S, A) at unvisited (t, s)."""
    rho = np.clip(rho, 0.0, None)
    d = rho.sum(-1, keepdims=True)
    return np.where(d > 1e-15, rho / np.where(d > 1e-15, d, 1.0), fallback)


def max_gap_lp(j: int, mdp: TabularMDP, pi_E, budget: float, cls: MomentClass) -> WorstGap:
    """Exact max of J(pi_E) - J(pi) subject to sup_{f in F} U_j(pi, f) <= budget (j = 1 or 3).

    Variables: rho (T S A) >= 0 on the flow polytope and u >= |L rho - m0|; c sum u <= budget.
    """
    j = check_moment(j)
    if j == 2:
        raise ConfigError("U_2 is not linear in the occupancy: use max_gap_offq")
    pi_E = as_policy(pi_E, mdp, "pi_E")
    L, m0, scale = _moment_operator(j, mdp, pi_E, cls)
    n, m = L.shape[1], L.shape[0]
    A_eq, b_eq = _flow_constraints(mdp)
    I = sp.identity(m, format="csr")
    A_ub = sp.vstack([
        sp.hstack([L, -I]),  # L rho - m0 <= u
        sp.hstack([-L, -I]),  # -(L rho - m0) <= u
        sp.hstack([sp.csr_matrix((1, n)), sp.csr_matrix(np.full((1, m), scale))]),
    ], format="csr")
    b_ub = np.concatenate([m0, -m0, [budget]])
    r = np.broadcast_to(mdp.r, (mdp.T, mdp.S, mdp.A)).ravel()
    res = linprog(
        c=np.concatenate([r, np.zeros(m)]),  # minimise J(pi) = sum rho r
        A_ub=A_ub, b_ub=b_ub,
        A_eq=sp.hstack([A_eq, sp.csr_matrix((A_eq.shape[0], m))], format="csr"), b_eq=b_eq,
        bounds=(0, None), method="highs",
    )
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on the gap LP: {res.message}")
    rho = res.x[:n].reshape(mdp.T, mdp.S, mdp.A)
    pi = policy_from_occupancy(mdp, rho, pi_E)
    # Report the policy's own numbers (by DP), not the LP's, so that an LP slip would show.
    return WorstGap(value(mdp, pi_E) - value(mdp, pi), pi, sup_payoff(j, mdp, pi, pi_E, cls), "LP")


def _worst_off_support(mdp: TabularMDP, pi_E: np.ndarray, support: np.ndarray):
    """Q^w and V^w of w: pi_E on the expert's support (T, S bool), the worst action off it."""
    Q = np.empty((mdp.T, mdp.S, mdp.A))
    V = np.zeros((mdp.T + 1, mdp.S))
    act = np.zeros((mdp.T, mdp.S, mdp.A))
    for t in range(mdp.T - 1, -1, -1):
        Q[t] = mdp.r + mdp.P @ V[t + 1]
        worst = np.eye(mdp.A)[Q[t].argmin(-1)]
        act[t] = np.where(support[t][:, None], pi_E[t], worst)
        V[t] = (act[t] * Q[t]).sum(-1)
    return Q, V, act


def max_gap_offq(mdp: TabularMDP, pi_E, budget: float, cls: MomentClass) -> WorstGap:
    """Worst gap found among the off-Q learners with sup_f U_2(pi, f) <= budget, by a search
    over the family described in the module docstring (box classes)."""
    pi_E = as_policy(pi_E, mdp, "pi_E")
    T = mdp.T
    B = cls.box_widths(T, mdp.S)[:, :, None]  # (T, S, 1) half-widths of the box
    dE = state_occupancy(mdp, pi_E)
    support = dE > 1e-15
    Qw, Vw, w = _worst_off_support(mdp, pi_E, support)
    # Moving probability q from pi_E to action a at (t, s) costs sup U_2 = B dE q |e_a - pi_E|_1 / T
    # (one step, so stationary and per-step classes agree) and loses dE q (V^w - Q^w(s, a)).
    dist = np.abs(np.eye(mdp.A)[None, None] - pi_E[:, :, None, :]).sum(-1)  # (T, S, A)
    price = B * dE[:, :, None] * dist / T
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(price > 0, np.minimum(1.0, budget / price), 0.0)
    loss = dE[:, :, None] * q * (Vw[:T, :, None] - Qw)
    candidates = []
    t, s, a = np.unravel_index(np.argmax(np.where(support[:, :, None], loss, -np.inf)), loss.shape)
    one = w.copy()
    one[t, s] = (1 - q[t, s, a]) * pi_E[t, s] + q[t, s, a] * np.eye(mdp.A)[a]
    candidates.append(one)
    # Same rate p everywhere on the support, toward each (t, s)'s worst action.
    a_star = Qw.argmin(-1)
    cost = np.sum(np.where(support, np.take_along_axis(price, a_star[..., None], -1)[..., 0], 0.0))
    if cost > 0:
        p = min(1.0, budget / cost)
        spread = w.copy()
        spread[support] = (1 - p) * pi_E[support] + p * np.eye(mdp.A)[a_star[support]]
        candidates.append(spread)
    gaps = [value(mdp, pi_E) - value(mdp, c) for c in candidates]
    i = int(np.argmax(gaps))
    return WorstGap(gaps[i], candidates[i], sup_payoff(2, mdp, candidates[i], pi_E, cls), "search")


def worst_gap(j: int, mdp: TabularMDP, pi_E, budget: float, cls: MomentClass) -> WorstGap:
    """The LP for j = 1, 3 and the off-Q search for j = 2."""
    if check_moment(j) == 2:
        return max_gap_offq(mdp, pi_E, budget, cls)
    return max_gap_lp(j, mdp, pi_E, budget, cls)


def bounds_class(j: int, con: C.Construction) -> MomentClass:
    """The moment class each row of Table 1 speaks of, on a construction.

    reward: f in [-1, 1], stationary (contains -r). off-Q: f_t in [-T, T] (contains -Q^pi_t).
    on-Q: f_t in [-H/2, H/2] with H = ``recoverability`` (contains -Q^E_t up to a per-state
    shift), so that the payoff scale is k = H and the upper bound T k eps = eps H T.
    """
    j = check_moment(j)
    if j == 1:
        return box_class(1.0, stationary=True)
    if j == 2:
        return box_class(float(con.mdp.T))
    return box_class(max(recoverability(con.mdp, con.expert), 1e-12) / 2.0)


# ---------------------------------------------------------------------------------------------
# The sweep


@dataclass(frozen=True)
class Row:
    """One line of the table: a moment class on a construction."""

    j: int
    construction: str  # key of CONSTRUCTIONS
    table1: str
    expected: tuple[float, float]  # the range of slopes Table 1 allows (a point for a tight row)
    gaps: np.ndarray = field(repr=False)  # (n_eps, n_T) worst gaps
    bounds: np.ndarray = field(repr=False)  # (n_eps, n_T) upper bounds T k eps
    slopes: np.ndarray = field(repr=False)  # (n_eps,) log-log slope of gap against T
    method: str = ""

    @property
    def label(self) -> str:
        return f"{MOMENT_NAMES[self.j]} on {self.construction}"


@dataclass(frozen=True)
class BoundsResult:
    Ts: np.ndarray
    eps: np.ndarray
    H: int
    rows: list[Row]
    tolerance: float

    def row_ok(self, row: Row) -> bool:
        lo, hi = row.expected
        inside = (row.slopes >= lo - self.tolerance) & (row.slopes <= hi + self.tolerance)
        under = np.all(row.gaps <= row.bounds * (1 + 1e-9) + 1e-12)
        return bool(np.all(inside) and under)

    @property
    def ok(self) -> bool:
        return all(self.row_ok(r) for r in self.rows)


def _constructions(H: int) -> dict:
    return {
        "one-state": C.reward_gap_mdp,
        "UNICYCLE": C.unicycle,
        "off-Q trap": C.off_q_trap,
        f"recoverable H={H}": lambda T: C.recoverable_mdp(T, H),
    }


def _spec(H: int) -> list[tuple[int, str, str, tuple[float, float]]]:
    """(j, construction, Table 1's bounds, the slope in T they imply)."""
    rec = f"recoverable H={H}"
    return [
        (1, "one-state", "O(eps T), Omega(eps T)", (1.0, 1.0)),
        (1, "UNICYCLE", "O(eps T)", (1.0, 1.0)),
        (2, "off-Q trap", "O(eps T^2), Omega(eps T^2)", (2.0, 2.0)),
        (2, rec, "O(eps T^2), recoverability does not help", (2.0, 2.0)),
        (3, rec, "O(eps H T), H fixed", (1.0, 1.0)),
        (3, "UNICYCLE", "Omega(eps T^2), H = T - 1 (Lemma 7)", (2.0, 2.0)),
    ]


def log_log_slope(x, y) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def default_Ts(T_min: int = 5, T_max: int = 200, num: int = 8) -> np.ndarray:
    """Integer horizons spaced evenly in log T."""
    if T_min < 2 or T_max <= T_min or num < 2:
        raise ConfigError(f"need 2 <= T_min < T_max and num >= 2, got {T_min}, {T_max}, {num}")
    return np.unique(np.round(np.geomspace(T_min, T_max, num)).astype(int))


def run_bounds(
    Ts=None,
    eps=(0.001, 0.002),
    H: int = 2,
    tolerance: float = 0.15,
    extra_rows: bool = True,
) -> BoundsResult:
    """Sweep T and eps; for each Table 1 row find the worst gap and fit its slope in T.

    Args:
        Ts: horizons (default ``default_Ts()``: 5 .. 200).
        eps: equilibrium accuracies; eps T_max should stay below 1, or a learner's deviation
            probabilities saturate at 1 and the gap stops scaling with eps.
        H: recovery length of ``recoverable_mdp``.
        tolerance: how far a measured slope may be from Table 1's (the issue asks 0.15).
        extra_rows: add Appendix E.1's mixed-moment value row (``mixed_value_row``).
    """
    Ts = default_Ts() if Ts is None else np.asarray(sorted(set(int(T) for T in Ts)))
    eps = np.atleast_1d(np.asarray(eps, dtype=np.float64))
    if len(Ts) < 2 or Ts.min() < 2:
        raise ConfigError(f"Ts = {Ts.tolist()}, expected at least two horizons >= 2")
    if np.any(eps <= 0) or np.any(eps >= 1):
        raise ConfigError(f"eps = {eps.tolist()}, expected values in (0, 1)")
    builders = _constructions(H)
    rows = []
    for j, name, table1, expected in _spec(H):
        gaps, bnds, method = _sweep(j, builders[name], Ts, eps, bounds_class)
        rows.append(Row(j, name, table1, expected, gaps, bnds, slopes(Ts, gaps), method))
    if extra_rows:
        rows.append(mixed_value_row(Ts, eps))
    return BoundsResult(Ts, eps, H, rows, tolerance)


def _sweep(j, build, Ts, eps, make_class):
    gaps = np.zeros((len(eps), len(Ts)))
    bnds = np.zeros_like(gaps)
    method = ""
    for b, T in enumerate(Ts):
        con = build(int(T))
        cls = make_class(j, con)
        k = payoff_scale(cls)
        for a, e in enumerate(eps):
            w = worst_gap(j, con.mdp, con.expert, k * e, cls)
            if w.sup_u > k * e * (1 + 1e-6) + 1e-9:
                raise RuntimeError(f"worst learner breaks its budget: {w.sup_u} > {k * e}")
            gaps[a, b], bnds[a, b], method = w.gap, T * k * e, w.method
    return gaps, bnds, method


def slopes(Ts, gaps) -> np.ndarray:
    return np.array([log_log_slope(Ts, g) if np.all(g > 0) else np.nan for g in gaps])


# ---------------------------------------------------------------------------------------------
# Reporting


def mixed_value_row(Ts, eps):
    """The bounds table's E.1 row: U_1 with the per-step box class that Lemma 9 needs, on UNICYCLE.

    Lemma 9 gives O(eps T^2) and Lemma 10 Omega(eps T), so Table 1's range of slopes is 1 to 2;
    the row's bound column is Lemma 9's 4 T^2 k eps. (The class contains r, so the measured
    worst gap is also under the reward bound T k eps and its slope is 1.)
    """
    Ts = np.asarray(Ts)
    eps = np.atleast_1d(eps)
    gaps = np.zeros((len(eps), len(Ts)))
    bnds = np.zeros_like(gaps)
    for b, T in enumerate(Ts):
        con = C.unicycle(int(T))
        cls = box_class(1.0, stationary=False)
        k = payoff_scale(cls)
        for a, e in enumerate(eps):
            gaps[a, b] = worst_gap(1, con.mdp, con.expert, k * e, cls).gap
            bnds[a, b] = 4.0 * T**2 * k * e
    return Row(1, "UNICYCLE, mixed value (E.1)", "O(eps T^2) (Lemma 9), Omega(eps T) (Lemma 10)",
               (1.0, 2.0), gaps, bnds, slopes(Ts, gaps), "LP")


def format_table(result: BoundsResult) -> str:
    """Markdown: Table 1 beside the measured slopes."""
    eps_cols = " | ".join(f"slope, eps={e:g}" for e in result.eps)
    head = f"| moments | construction | Table 1 | Table 1 slope | {eps_cols} | gap / bound at T={result.Ts[-1]} | method | agrees |"
    sep = "|" + "---|" * (7 + len(result.eps))
    lines = [head, sep]
    for row in result.rows:
        lo, hi = row.expected
        expect = f"{lo:g}" if lo == hi else f"{lo:g} to {hi:g}"
        slopes = " | ".join(f"{s:.3f}" for s in row.slopes)
        ratio = row.gaps[0, -1] / row.bounds[0, -1]
        ok = "yes" if result.row_ok(row) else "NO"
        lines.append(f"| {MOMENT_NAMES.get(row.j, row.j)} | {row.construction} | {row.table1} | "
                     f"{expect} | {slopes} | {ratio:.3f} | {row.method} | {ok} |")
    Ts = ", ".join(str(T) for T in result.Ts)
    lines.append("")
    lines.append(f"T in {{{Ts}}}; k = 2B is the payoff scale of each row's class; tolerance "
                 f"{result.tolerance:g} on the slopes; every worst gap is under its row's bound "
                 f"(T k eps, Lemma 9's 4 T^2 k eps for E.1): "
                 f"{all(np.all(r.gaps <= r.bounds * (1 + 1e-9) + 1e-12) for r in result.rows)}.")
    return "\n".join(lines)


def plot(result: BoundsResult, path: pathlib.Path) -> pathlib.Path:
    """Log-log plot of worst gap against T (first eps), bounds dashed; written as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 5))
    markers = "osD^v<>p"
    for i, row in enumerate(result.rows):
        colour = f"C{i}"
        # rows that coincide (same worst learner) stay visible: shrinking markers, thinning lines
        ax.loglog(result.Ts, row.gaps[0], marker=markers[i % len(markers)], color=colour,
                  markersize=9 - i, linewidth=2.5 - 0.25 * i, markerfacecolor="none",
                  label=f"{row.label} (slope {row.slopes[0]:.2f})")
        ax.loglog(result.Ts, row.bounds[0], "--", color=colour, alpha=0.5)
    ax.set_xlabel("horizon T")
    ax.set_ylabel(f"worst imitation gap J(pi_E) - J(pi), eps = {result.eps[0]:g}")
    ax.set_title("Table 1: measured worst gaps (solid) and upper bounds T k eps (dashed)")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# Lemma 8


@dataclass(frozen=True)
class Lemma8Check:
    """One instance: sup_f U_j of the dual solver's policy against Lemma 8's bound
    Q_M sqrt(2 delta / alpha) + alpha T (ln|A| + ln|S|), delta the regularised duality gap."""

    j: int
    sup_u: float
    bound: float
    alpha: float
    reg_gap: float
    entropy_term: float

    @property
    def holds(self) -> bool:
        return self.sup_u <= self.bound + 1e-12


def lemma8_check(mdp: TabularMDP, pi_E, j: int, alpha: float, n_iter: int = 30,
                 cls: MomentClass | None = None) -> Lemma8Check:
    """Run the dual solver for n_iter iterations at temperature alpha (no early stop) and check
    Lemma 8 on the pair (pi_hat, f_bar) it returns, whose regularised duality gap is measured."""
    from moma.tabular.payoffs import default_class
    from moma.tabular.solvers import NotReachedWarning, q_range, solve_dual

    cls = default_class(j, mdp) if cls is None else cls
    # Theorem 1's own schedule (lr = 1), n_iter steps on purpose: delta = 1e-300 is never reached
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotReachedWarning)
        res = solve_dual(j, mdp, pi_E, delta=1e-300, cls=cls, max_iter=n_iter, lr=1.0, alpha=alpha)
    i = int(np.argmin(res.gaps))
    reg_gap = max(float(res.reg_gaps[i]), 0.0)
    ent = alpha * mdp.T * (np.log(mdp.A) + np.log(mdp.S))
    bound = q_range(j, cls) * np.sqrt(2 * reg_gap / alpha) + ent
    return Lemma8Check(j, res.best_gap, float(bound), alpha, reg_gap, float(ent))


def lemma8_sweep(n_mdps: int = 5, seed: int = 0, alphas=(0.01, 0.1, 1.0)) -> list[Lemma8Check]:
    """Lemma 8 on random MDPs (S, A in 2..4, T in 2..6), random experts, every j and alpha."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_mdps):
        mdp = random_mdp(int(rng.integers(2, 5)), int(rng.integers(2, 5)), int(rng.integers(2, 7)), rng)
        pi_E = random_policy(mdp, rng)
        for j in (1, 2, 3):
            for alpha in alphas:
                out.append(lemma8_check(mdp, pi_E, j, alpha))
    return out


def demo_section(out_dir: pathlib.Path, quick: bool = True) -> str:
    """Markdown for the demo report: a bounds table (quick: T in 5..80, five horizons), its PNG
    in out_dir, and the Lemma 8 check."""
    out_dir = pathlib.Path(out_dir)
    Ts = default_Ts(5, 80, 5) if quick else default_Ts()
    result = run_bounds(Ts=Ts, eps=(0.002,) if quick else (0.001, 0.002))
    png = plot(result, out_dir / "tabular_bounds.png")
    checks = lemma8_sweep(n_mdps=2 if quick else 5)
    held = sum(c.holds for c in checks)
    return "\n".join([
        "## Exact tabular bounds (Table 1)",
        "",
        "Worst imitation gap of learners with sup_f U_j(pi, f) <= k eps, on the paper's "
        "constructions (exact LPs for reward and on-Q moments, a policy search for off-Q), "
        "and its log-log slope in T beside Table 1.",
        "",
        format_table(result),
        "",
        f"![bounds]({png.name})",
        "",
        f"Lemma 8 on random MDPs: the bound holds in {held} of {len(checks)} cases "
        f"(largest sup U / bound = {max(c.sup_u / c.bound for c in checks):.3f}).",
        "",
    ])


# ---------------------------------------------------------------------------------------------
# The "bounds" trainer of moma.experiments (registered there as moma.tabular.bounds:train_run)
#
# A run's spec names a construction as its environment ("UNICYCLE", "one-state", "off-Q trap" or
# "recoverable") and overrides ``moments`` ("reward", "off-q", "on-q"), ``horizon`` and ``eps``.
# The answer is exact (the LP or the off-Q search above), so the seed changes nothing.

_MOMENTS = {"reward": 1, "off-q": 2, "on-q": 3}


@dataclasses.dataclass(frozen=True)
class BoundsRunConfig:
    moments: str = "reward"
    """Which payoff: "reward" (U_1), "off-q" (U_2) or "on-q" (U_3)."""
    horizon: int = 20
    """The horizon T of the construction."""
    eps: float = 0.001
    """Equilibrium accuracy: learners with sup_f U_j <= k eps (the paper's Psi{eps})."""
    H: int = 2
    """Recovery length, for the "recoverable" construction."""


def _construction(env: str, T: int, H: int) -> C.Construction:
    builders = {
        "UNICYCLE": C.unicycle,
        "one-state": C.reward_gap_mdp,
        "off-Q trap": C.off_q_trap,
        "recoverable": lambda T: C.recoverable_mdp(T, H),
    }
    if env not in builders:
        raise ConfigError(f"env {env!r} is not a tabular construction; known: {', '.join(builders)}")
    return builders[env](T)


def train_run(spec, ctx) -> dict[str, float]:
    cfg = ctx.config(BoundsRunConfig())
    if cfg.moments not in _MOMENTS:
        raise ConfigError(f"moments = {cfg.moments!r}, expected one of {', '.join(_MOMENTS)}")
    j = _MOMENTS[cfg.moments]
    con = _construction(spec.env, int(cfg.horizon), int(cfg.H))
    cls = bounds_class(j, con)
    k = payoff_scale(cls)
    worst = worst_gap(j, con.mdp, con.expert, k * cfg.eps, cls)
    # the worst learner's exact return is the run's one "evaluation"
    ctx.record_eval(0, [value(con.mdp, worst.policy)])
    ctx.save_policy({"policy": worst.policy, "method": worst.method})
    return {"gap": worst.gap, "bound": con.mdp.T * k * cfg.eps, "sup_u": worst.sup_u,
            "expert_return": value(con.mdp, con.expert)}
