"""Slow learning tests: each online learner improves on CartPole with moma's own demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

from moma.experiments import RunSpec

from .test_online import run_algorithm

pytestmark = pytest.mark.slow


class BalancingExpert:
    """A scripted CartPole expert (push towards where the pole falls): 500 on every seed."""

    def act(self, obs, deterministic=True, rng=None):
        obs = np.asarray(obs)
        return (obs[..., 2] + 0.5 * obs[..., 3] > 0).astype(np.int64)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from moma.data import save_demos
    from moma.experts import collect_demos

    ds = collect_demos(BalancingExpert(), "CartPole-v1", 5, seed=0)
    assert ds.returns.mean() == 500
    path = tmp_path_factory.mktemp("demos") / "cartpole.npz"
    save_demos(ds, path)
    return path


def curve(tmp_path):
    from moma.logging import read_jsonl

    return [e["mean"] for e in read_jsonl(tmp_path / "evals.jsonl")]


@pytest.mark.parametrize("algo,extra", [("adril", {"f_update_every": 1000, "restart_every": None}), ("sqil", {})])
def test_soft_q_learners_imitate_cartpole(algo, extra, demos, tmp_path):
    import importlib

    from moma.demo_online import QUICK

    spec = RunSpec(algo, "CartPole-v1", data=str(demos), n_trajectories=5, overrides={**QUICK, **extra})
    run_algorithm(importlib.import_module(f"moma.algorithms.{algo}"), spec, tmp_path)
    j = curve(tmp_path)
    assert j[0] < 100 and max(j[-2:]) > 400, j


def test_gail_improves_on_cartpole(demos, tmp_path):
    from moma.algorithms import gail

    overrides = dict(steps=16_000, eval_every=8_000, eval_episodes=5, n_envs=4, n_steps=128, n_epochs=4, hidden=[64, 64],
                     f_hidden=[64, 64], f_updates_per_round=10)
    spec = RunSpec("gail", "CartPole-v1", data=str(demos), n_trajectories=5, overrides=overrides)
    run_algorithm(gail, spec, tmp_path)
    j = curve(tmp_path)
    # PPO's untrained deterministic policy can already balance for a while (seed 0: J = 420), so
    # the test asks for the expert's level at the end and a gain over the start
    assert j[-1] >= 475 and j[-1] > j[0], j
