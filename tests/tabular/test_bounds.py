import numpy as np
import pytest

from moma.errors import ConfigError
from moma.tabular import constructions as C
from moma.tabular.bounds import (
    bounds_class,
    default_Ts,
    demo_section,
    format_table,
    log_log_slope,
    max_gap_lp,
    max_gap_offq,
    plot,
    run_bounds,
    worst_gap,
)
from moma.tabular.mdp import occupancy, random_mdp, random_policy, value
from moma.tabular.payoffs import box_class, payoff_scale, sup_payoff


def test_lp_finds_the_closed_form_worst_gaps():
    T, eps = 30, 0.004
    # one state: any learner erring with total mass eps T loses exactly eps T
    con = C.reward_gap_mdp(T)
    w = max_gap_lp(1, con.mdp, con.expert, 2 * eps, box_class(1.0, stationary=True))
    assert w.gap == pytest.approx(eps * T, rel=1e-7)
    # on-Q on UNICYCLE with the class of half-width H / 2: leave at t = 1 with prob eps T
    con = C.unicycle(T)
    cls = bounds_class(3, con)
    w = max_gap_lp(3, con.mdp, con.expert, payoff_scale(cls) * eps, cls)
    assert w.gap == pytest.approx(eps * T * (T - 1), rel=1e-7)
    assert w.sup_u <= payoff_scale(cls) * eps * (1 + 1e-7)


def test_lp_worst_gap_dominates_feasible_random_learners():
    # any policy within the budget is feasible for the LP, so the LP's gap is at least its gap
    rng = np.random.default_rng(0)
    mdp = random_mdp(3, 2, 4, rng)
    pi_E = random_policy(mdp, rng)
    for j in (1, 3):
        cls = box_class(1.0, stationary=(j == 1))
        for _ in range(10):
            pi = random_policy(mdp, rng)
            budget = sup_payoff(j, mdp, pi, pi_E, cls)
            w = max_gap_lp(j, mdp, pi_E, budget, cls)
            assert w.gap >= value(mdp, pi_E) - value(mdp, pi) - 1e-8
            assert w.sup_u <= budget + 1e-8
            # the LP's policy reproduces an occupancy on the flow polytope
            assert np.allclose(occupancy(mdp, w.policy).sum((1, 2)), 1.0)


def test_offq_search_on_the_trap_is_order_eps_T_squared_and_feasible():
    T, eps = 50, 0.002
    con = C.off_q_trap(T)
    cls = bounds_class(2, con)
    w = max_gap_offq(con.mdp, con.expert, payoff_scale(cls) * eps, cls)
    assert w.sup_u <= payoff_scale(cls) * eps * (1 + 1e-9)
    assert w.gap == pytest.approx(eps * T * (T - 1), rel=1e-9)  # leave at once, never return
    assert w.gap <= T * payoff_scale(cls) * eps


def test_worst_gaps_stay_under_the_table_1_bounds_on_random_mdps():
    rng = np.random.default_rng(7)
    for _ in range(3):
        mdp = random_mdp(3, 2, 5, rng)
        con = C.Construction(mdp, random_policy(mdp, rng), "random")
        for j in (1, 2, 3):
            cls = bounds_class(j, con)
            k = payoff_scale(cls)
            w = worst_gap(j, mdp, con.expert, k * 0.01, cls)
            assert w.gap <= mdp.T * k * 0.01 + 1e-9


def test_run_bounds_slopes_agree_with_table_1():
    result = run_bounds(Ts=default_Ts(5, 60, 4), eps=(0.002,))
    assert result.ok
    by_name = {(r.j, r.construction): r for r in result.rows}
    assert by_name[(1, "one-state")].slopes[0] == pytest.approx(1.0, abs=0.15)
    assert by_name[(2, "off-Q trap")].slopes[0] == pytest.approx(2.0, abs=0.15)
    assert by_name[(3, "recoverable H=2")].slopes[0] == pytest.approx(1.0, abs=0.15)
    assert by_name[(3, "UNICYCLE")].slopes[0] == pytest.approx(2.0, abs=0.15)
    table = format_table(result)
    assert table.count("| yes |") == len(result.rows) and "| NO |" not in table


def test_gaps_scale_linearly_in_eps():
    result = run_bounds(Ts=[10, 20], eps=(0.001, 0.004), extra_rows=False)
    for row in result.rows:
        assert log_log_slope([0.001, 0.004], row.gaps[:, -1]) == pytest.approx(1.0, abs=0.05)


def test_a_wrong_expectation_is_reported_as_disagreement():
    result = run_bounds(Ts=[5, 10, 20], eps=(0.002,), extra_rows=False)
    row = result.rows[0]
    wrong = type(row)(row.j, row.construction, row.table1, (2.0, 2.0), row.gaps, row.bounds, row.slopes)
    assert not result.row_ok(wrong)


def test_run_bounds_validates_its_inputs():
    with pytest.raises(ConfigError, match="eps"):
        run_bounds(Ts=[5, 10], eps=(0.0,))
    with pytest.raises(ConfigError, match="T_min"):
        default_Ts(10, 5)


def test_plot_and_demo_section_write_pngs(tmp_path):
    result = run_bounds(Ts=[5, 10], eps=(0.002,), extra_rows=False)
    png = plot(result, tmp_path / "b.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = demo_section(tmp_path / "demo", quick=True)
    assert (tmp_path / "demo" / "tabular_bounds.png").exists()
    assert "| on-Q | UNICYCLE |" in md and "Lemma 8" in md and "NO" not in md
