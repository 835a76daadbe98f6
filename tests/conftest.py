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
