"""Collecting demonstrations from any expert: n trajectories, seeds recorded, returns stored."""

from __future__ import annotations

from typing import Any

import numpy as np

from moma.config import refuse_renamed
from moma.data.dataset import Dataset
from moma.rollout import run_episodes


@refuse_renamed(n_trajs="n_trajectories")
def collect_demos(
    expert: Any,
    env: Any,
    n_trajectories: int,
    seed: int = 0,
    n_envs: int | None = None,
    deterministic: bool = True,
    rng: np.random.Generator | None = None,
    progress=None,
) -> Dataset:
    """Roll out ``expert`` for ``n_trajectories`` episodes (episode k seeded ``seed + k``) into a Dataset.

    Each trajectory keeps its final observation, rewards, how it ended, its seed and return. An
    expert that reads the full state of a truncated environment (``EnvInfo.expert_obs``) is fed
    ``info["full_obs"]``; the stored observations are what the learner sees. ``env``: an id, a
    ``gymnasium.Env`` instance or a factory (``moma.envs.as_env_source``); the Dataset records its id."""
    from moma.envs.registry import expert_reads
    from moma.envs import as_env_source

    env_id = as_env_source(env)
    episodes = run_episodes(
        expert,
        env_id,
        n_trajectories,
        seed=seed,
        n_envs=n_envs,
        deterministic=deterministic,
        actor_obs=expert_reads(env_id, expert),
        rng=rng,
        progress=progress,
    )
    trajs = []
    for i, episode in enumerate(episodes):
        meta = dict(episode.trajectory.meta, index=i)
        trajs.append(episode.trajectory.replace(meta=meta))
    returns = np.array([t.ret for t in trajs])
    return Dataset(
        trajs,
        env_id=str(env_id),
        meta={
            "expert": repr(expert),
            "seed": seed,
            "deterministic": deterministic,
            "mean_return": float(returns.mean()),
            "std_return": float(returns.std()),
        },
    )
