"""AdVIL's collapse detector on synthetic policy-loss curves."""

import numpy as np

from moma.algorithms.collapse import CollapseConfig, CollapseDetector


def steady(n=120, seed=0, noise=0.01):
    rng = np.random.default_rng(seed)
    return 1.0 + np.exp(-np.arange(n) / 30.0) - 0.002 * np.arange(n) + noise * rng.standard_normal(n)


def test_a_steady_noisy_decrease_is_not_a_collapse():
    for seed in range(5):
        det = CollapseDetector.replay(steady(seed=seed))
        assert not det.collapsed and det.choice() is None and det.chosen_step() is None


def test_one_outlier_is_not_a_collapse():
    curve = steady()
    curve[80] += 1.0
    assert not CollapseDetector.replay(curve).collapsed


def test_large_fluctuations_after_a_steady_decrease_are_caught_near_their_onset():
    rng = np.random.default_rng(1)
    curve = steady(150)
    onset = 100
    curve[onset:] += rng.choice([-1, 1], size=50) * rng.uniform(0.3, 1.0, size=50)  # sudden large swings
    steps = [250 * (i + 1) for i in range(len(curve))]
    det = CollapseDetector.replay(curve, steps)
    assert det.collapsed
    assert steps[onset] <= det.onset <= steps[onset + 3]
    chosen = det.chosen_step()
    assert chosen is not None and steps[onset - 10] <= chosen <= steps[onset - 2]  # healthy, just before


def test_the_choice_keeps_the_snapshot_from_before_the_onset():
    rng = np.random.default_rng(2)
    curve = steady(150)
    curve[110:] += rng.choice([-1, 1], size=40) * 2.0
    det = CollapseDetector(CollapseConfig())
    for i, v in enumerate(curve):
        det.update(i, v, snapshot=lambda i=i: f"weights at {i}")
        if det.collapsed:
            break
    step, snap = det.choice()
    assert snap == f"weights at {step}" and step <= det.onset - det.config.margin
    assert step == det.chosen_step()


def test_a_non_finite_loss_is_a_collapse():
    curve = steady(60)
    curve[50] = np.nan
    det = CollapseDetector.replay(curve)
    assert det.collapsed and det.onset == 50


def test_state_round_trip_continues_identically():
    rng = np.random.default_rng(3)
    curve = steady(150)
    curve[100:] += rng.choice([-1, 1], size=50) * 1.0
    whole = CollapseDetector.replay(curve)
    first = CollapseDetector()
    for i, v in enumerate(curve[:70]):
        first.update(i, v)
    second = CollapseDetector()
    second.load_state_dict(first.state_dict())
    for i, v in enumerate(curve[70:], start=70):
        second.update(i, v)
        if second.collapsed:
            break
    assert second.collapsed == whole.collapsed and second.onset == whole.onset
