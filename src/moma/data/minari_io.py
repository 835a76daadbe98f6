"""Minari datasets (optional extra: ``pip install 'moma-il[minari]'``).

``load_minari(dataset_id)`` reads a dataset already on this machine (moma never downloads at run
time); ``export_minari(dataset, dataset_id, env_id)`` writes moma data as a Minari dataset.
Minari episodes carry their final observation, so only trajectories that recorded it can be
exported; the error says which one lacks it.
"""

from __future__ import annotations

import numpy as np

from moma.data.dataset import Dataset
from moma.data.trajectory import Trajectory
from moma.errors import ConfigError, DataError


def _minari():
    try:
        import minari
    except ImportError:
        raise ConfigError("Minari support needs the optional extra: pip install 'moma-il[minari]'") from None
    return minari


def load_minari(dataset_id: str) -> Dataset:
    minari = _minari()
    try:
        ds = minari.load_dataset(dataset_id, download=False)
    except (FileNotFoundError, ValueError) as err:
        raise DataError(f"minari:{dataset_id}: cannot load this local Minari dataset ({err})") from None
    trajs = []
    for i, ep in enumerate(ds.iterate_episodes()):
        if not isinstance(ep.observations, np.ndarray):
            raise DataError(f"minari:{dataset_id}, trajectory {i}: field 'observations': moma reads flat array observations, got {type(ep.observations).__name__}")
        trajs.append(
            Trajectory(
                obs=ep.observations,
                acts=ep.actions,
                rewards=ep.rewards,
                terminated=bool(ep.terminations[-1]),
                truncated=bool(ep.truncations[-1]) and not bool(ep.terminations[-1]),
                meta={"source": f"minari:{dataset_id}", "index": i, "episode_id": int(ep.id)},
            )
        )
    env_id = None
    if ds.spec.env_spec is not None:
        env_id = ds.spec.env_spec.id
    return Dataset(trajs, source=f"minari:{dataset_id}", env_id=env_id, meta={"format": "minari"})


def export_minari(dataset: Dataset, dataset_id: str, env_id: str | None = None, author: str = "moma", author_email: str = "unknown"):
    """Write ``dataset`` as a local Minari dataset named ``dataset_id``; returns it."""
    minari = _minari()
    from minari.data_collector import EpisodeBuffer

    from moma.envs import env_spaces, register_moma_envs

    register_moma_envs()
    env_id = env_id or dataset.env_id
    if env_id is None:
        raise ConfigError("a Minari export needs the environment id (--env)")
    buffers = []
    for i, t in enumerate(dataset):
        if not t.has_final_obs:
            raise DataError(
                f"{dataset.source or 'dataset'}, trajectory {i}: Minari episodes need the final observation, "
                "which this trajectory did not record"
            )
        n = len(t)
        rewards = t.rewards if t.rewards is not None else np.zeros(n)
        terminations = np.zeros(n, dtype=bool)
        truncations = np.zeros(n, dtype=bool)
        terminations[-1], truncations[-1] = t.terminated, t.truncated
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=t.meta.get("seed"),
                observations=np.asarray(t.obs),
                actions=np.asarray(t.acts),
                rewards=list(map(float, rewards)),
                terminations=list(map(bool, terminations)),
                truncations=list(map(bool, truncations)),
                infos={},
            )
        )
    observation_space, action_space = env_spaces(env_id)
    if dataset_id in minari.list_local_datasets():
        raise ConfigError(f"minari:{dataset_id} already exists; Minari datasets cannot be overwritten, pick another id")
    return minari.create_dataset_from_buffers(
        dataset_id,
        buffers,
        env=env_id,
        eval_env=env_id,
        author=author,
        author_email=author_email,
        observation_space=observation_space,
        action_space=action_space,
        algorithm_name="moma",
        description=f"exported by moma from {dataset.source or 'memory'}",
    )
