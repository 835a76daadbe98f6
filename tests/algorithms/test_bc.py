"""Behavioural cloning learns CartPole from moma's own demonstrations (slow: minutes)."""

import numpy as np
import pytest
import torch


class _Balancer:
    """A scripted CartPole expert (push towards where the pole falls): 500 every episode."""

    def act(self, obs, deterministic=True, rng=None):
        obs = np.asarray(obs)
        return (obs[..., 2] + 0.5 * obs[..., 3] > 0).astype(np.int64)


@pytest.mark.slow
def test_bc_learns_cartpole_from_moma_demos():
    from moma.algorithms import bc
    from moma.algorithms import offline as O
    from moma.evaluation import evaluate
    from moma.experts import collect_demos

    torch.set_num_threads(1)
    demos = collect_demos(_Balancer(), "CartPole-v1", 5, seed=0)
    assert demos.returns.mean() == 500
    data = O.prepare_data(demos, "CartPole-v1")
    learner = bc.BC.train_stacked(bc.Config(steps=3000, progress=False), data, seeds=[0])
    result = evaluate(learner.policy(0), "CartPole-v1", n_episodes=10)
    assert result.mean >= 450, result


@pytest.mark.slow
def test_bc_learns_pendulum_swing_up_better_than_random(paper_dir):
    """On the paper's Pendulum demos (25 x 200 steps), BC beats a random policy by far."""
    from moma.algorithms import bc
    from moma.algorithms import offline as O
    from moma.evaluation import evaluate

    torch.set_num_threads(1)
    data = O.load_data(paper_dir / "Pendulum-v0" / "demos.npz", "Pendulum-v1", 10, trusted=True)
    learner = bc.BC.train_stacked(bc.Config(steps=5000, progress=False), data, seeds=[0])
    assert evaluate(learner.policy(0), "Pendulum-v1", n_episodes=10).mean > -600
