import math

import numpy as np
import pytest

from moma.envs.forest import GOAL_Y, HEADING_GRID, START, Forest, ForestDemonstrator, ForestEnv, render_forest


def test_layout_follows_the_authors_formula():
    f = Forest.from_seed(0)
    rng = np.random.default_rng(0)
    u, u2, u3 = rng.random(100), rng.random(100), rng.random(100)
    i = 37  # row 3, column 7
    assert f.centres[i, 0] == pytest.approx(30 + 5 * u[i])
    assert f.centres[i, 1] == pytest.approx(5 + 70 + 5 * u2[i])
    assert f.radii[i] == pytest.approx(2 + u3[i])
    assert f.centres.shape == (100, 2) and (f.radii >= 2).all() and (f.radii <= 3).all()
    assert not np.allclose(Forest.from_seed(1).centres, f.centres)


def one_tree(cx, cy, r):
    return Forest(centres=np.array([[cx, cy]]), radii=np.array([r]))


def test_perception_bit_by_hand():
    f = one_tree(50.0, 10.0, 2.0)
    # straight up from (50, 2): midpoint (50, 4.5) is outside (|dy| 5.5), endpoint (50, 7) is outside (3 > 2)
    assert f.blocked(50.0, 2.0, math.pi / 2) == 0.0
    # from (50, 4): endpoint (50, 9) is 1 from the centre: inside
    assert f.blocked(50.0, 4.0, math.pi / 2) == 1.0
    # from (50, 6): midpoint (50, 8.5) is inside, endpoint (50, 11) is inside too
    assert f.blocked(50.0, 6.0, math.pi / 2) == 1.0
    # from (50, 7.5): the midpoint (50, 10) is the centre; the endpoint (50, 12.5) is 2.5 away: outside
    assert f.blocked(50.0, 7.5, math.pi / 2) == 1.0
    # heading right (theta = 0) from (50, 4) passes below the tree: endpoint (55, 4) is far
    assert f.blocked(50.0, 4.0, 0.0) == 0.0
    # vectorised over headings
    np.testing.assert_array_equal(f.blocked(50.0, 4.0, np.array([0.0, math.pi / 2, math.pi])), [0.0, 1.0, 0.0])


def test_step_dynamics_and_scores():
    env = ForestEnv()
    env.forest = one_tree(50.0, 30.0, 2.0)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, [50, 0, math.pi / 2, 0])
    obs, r, term, trunc, info = env.step([math.pi / 2])
    np.testing.assert_allclose(obs[:3], [50, 5, math.pi / 2], atol=1e-6)
    assert r == pytest.approx(5.0) and not term
    # action clipped to [0, pi]
    obs, r, *_ = env.step([10.0])
    assert obs[2] == pytest.approx(math.pi) and obs[0] == pytest.approx(45.0) and r == pytest.approx(0.0, abs=1e-9)


def test_crash_scores_the_y_reached():
    env = ForestEnv()
    env.forest = one_tree(50.0, 12.0, 2.0)
    env.reset()
    _, r1, t1, *_ = env.step([math.pi / 2])  # to (50, 5): endpoint 10 is inside the tree? |10 - 12| = 2: not inside
    assert not t1
    obs, r2, t2, _, info = env.step([math.pi / 2])  # next midpoint (50, 7.5)... endpoint (50, 10) is 2 away: boundary
    if not t2:
        obs, r2, t2, _, info = env.step([math.pi / 2])
    assert t2 and info["outcome"] == "crash"
    assert info["score"] == pytest.approx(obs[1])  # the drone stops before the tree; its y is the score


def test_leaving_the_arena_scores_zero_and_goal_scores_100():
    env = ForestEnv()
    env.forest = one_tree(-50.0, -50.0, 1.0)  # no tree in the way
    env.reset()
    total, done = 0.0, False
    while not done:
        _, r, done, trunc, info = env.step([0.05])  # nearly flat to the right
        total += r
    assert info["outcome"] == "left the arena" and info["score"] == 0.0 and total == pytest.approx(0.0, abs=1e-9)
    env.reset()
    total, done = 0.0, False
    while not done:
        _, r, done, trunc, info = env.step([math.pi / 2])
        total += r
    assert info["outcome"] == "through" and total == pytest.approx(GOAL_Y)


def test_demonstrator_keeps_heading_when_clear_and_swerves_by_more_than_pi_over_4():
    demo = ForestDemonstrator(seed=0)
    demo.forest = one_tree(50.0, 10.0, 2.0)
    a = demo.act(np.array([50.0, 0.0, math.pi / 2, 0.0]))
    assert a.shape == (1,) and a[0] == pytest.approx(math.pi / 2)
    rng = np.random.default_rng(0)
    swerves = demo.act(np.tile([50.0, 4.0, math.pi / 2, 1.0], (200, 1)), rng=rng)[:, 0]
    assert (np.abs(swerves - math.pi / 2) > math.pi / 4).all()
    assert (swerves < math.pi / 2).any() and (swerves > math.pi / 2).any()  # both ways: multimodal
    assert (np.abs(swerves[:, None] - HEADING_GRID[None]).min(axis=1) < 1e-6).all()  # on the 0.1 rad grid
    # a heading on the boundary (0 or pi) is not kept even when clear
    assert demo.act(np.array([50.0, 0.0, 0.0, 0.0]), rng=rng)[0] > math.pi / 4


def test_demonstrator_scores_like_the_papers():
    from moma.experts import collect_demos

    d = collect_demos(ForestDemonstrator(seed=0), "moma/Forest-v0", 100, seed=0)
    assert 45 < d.returns.mean() < 85  # the paper's demonstrator: about 65


def test_render_draws_paths(tmp_path):
    fig = render_forest(Forest.from_seed(0), [np.array([[50, 0], [50, 5]])], labels=["a"])
    fig.savefig(tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 1000
    env = ForestEnv(render_mode="rgb_array")
    env.reset()
    image = env.render()
    assert image.ndim == 3 and image.shape[2] == 3


def test_straight_score_by_hand():
    from moma.envs.forest import straight_score

    assert straight_score(one_tree(50.0, 3.0, 2.0)) == 0.0  # the first step's endpoint (50, 5) is inside
    # tree (50, 12), r 2: from y 0 and 5 the midpoint and endpoint stay outside (the endpoint
    # (50, 10) is exactly 2 away: not inside); from y 10 the midpoint (50, 12.5) is inside
    assert straight_score(one_tree(50.0, 12.0, 2.0)) == 10.0
    assert straight_score(one_tree(80.0, 50.0, 2.0)) == GOAL_Y


def test_the_default_layout_is_the_rules_and_has_a_tree_dead_ahead():
    """The default layout is not picked by hand: it is the first seed whose straight flight
    crashes on the first step, as the paper's DAgger did; layouts before it do not."""
    from moma.envs.forest import DEFAULT_LAYOUT_SEED, paper_like_layout_seed, straight_score

    assert paper_like_layout_seed() == DEFAULT_LAYOUT_SEED
    assert straight_score(Forest.from_seed(DEFAULT_LAYOUT_SEED)) == 0.0
    assert all(straight_score(Forest.from_seed(s)) > 0 for s in range(DEFAULT_LAYOUT_SEED))
    np.testing.assert_allclose(ForestEnv().forest.centres, Forest.from_seed(DEFAULT_LAYOUT_SEED).centres)


def test_demonstrator_score_is_the_mean_of_its_episodes():
    from moma.envs.forest import demonstrator_score

    env, expert = ForestEnv(), ForestDemonstrator(seed=3)
    scores = []
    for _ in range(4):
        obs, _ = env.reset()
        done, total = False, 0.0
        while not done:
            obs, r, term, trunc, info = env.step(expert.act(obs))
            total += r
            done = term or trunc
        assert total == pytest.approx(info["score"])
        scores.append(total)
    assert demonstrator_score(ForestEnv().layout_seed, episodes=4, seed=3) == pytest.approx(np.mean(scores))
