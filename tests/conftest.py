"""Shared fixtures. Tests that need the paper's released data skip, saying why, where it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def paper_dir() -> Path:
    from moma.paths import paper_experts_dir

    path = paper_experts_dir()
    if path is None:
        pytest.skip("the paper's experts and demos (../shared/data/paper-experts) are not on this machine")
    return path


@pytest.fixture(scope="session")
def cartpole_expert_dir(tmp_path_factory) -> Path:
    """A small PPO CartPole expert trained once per session (a few seconds, not necessarily good)."""
    from moma.experts.train import train_expert

    out = tmp_path_factory.mktemp("cartpole-expert")
    train_expert("CartPole-v1", out, total_timesteps=2_048, seed=0, progress_bar=False, eval_episodes=2, checkpoint_every=1024)
    return out


@pytest.fixture(scope="session")
def pendulum_demos():
    """Two Pendulum demonstrations of a fixed energy-shaping swing-up (deterministic, not an expert)."""
    import numpy as np

    import moma
    from moma.envs import make_env
    from moma.experts.base import CallableExpert

    env = make_env("Pendulum-v1")
    expert = CallableExpert(lambda obs: np.clip(-8 * np.arctan2(obs[:, 1], obs[:, 0]) - 1.5 * obs[:, 2], -2, 2)[:, None],
                            env.observation_space, env.action_space)
    return moma.collect_demos(expert, "Pendulum-v1", n_trajectories=2, seed=0)
