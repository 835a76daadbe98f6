"""Minari datasets (optional extra: ``pip install 'moma-il[minari]'``).

``load_minari(dataset_id)`` reads a dataset already on this machine (moma never downloads at run
time); ``export_minari(dataset, dataset_id, env_id)`` writes moma data as a Minari dataset.
Minari episodes carry their final observation, so only trajectories that recorded it can be
exported; the error says which one lacks it.
"""

from __future__ import annotations

from typing import Any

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
    """The local Minari dataset ``dataset_id`` as a moma ``Dataset``: each episode's seed in its
    trajectory's ``meta["seed"]`` (when the dataset recorded one), the dataset's metadata (author,
    algorithm, description, versions) in the ``Dataset``'s ``meta``. What the episodes need is
    checked against what moma reads from one file (``moma.files.ReadBudget``) before they are
    read, as the metadata counts them, and again as they come."""
    from moma.files import ReadBudget

    minari = _minari()
    name = f"minari:{dataset_id}"
    try:
        ds = minari.load_dataset(dataset_id, download=False)
    except (FileNotFoundError, ValueError) as err:
        raise DataError(f"{name}: cannot load this local Minari dataset ({err})") from None
    budget = ReadBudget(name)
    steps, episodes = int(ds.total_steps), int(ds.total_episodes)
    per_obs, per_act = _space_bytes(ds.observation_space), _space_bytes(ds.action_space)
    charged = (steps + episodes) * per_obs + steps * (per_act + _STEP_BYTES)
    budget.take(charged, f"its {episodes} episodes of {steps} steps in all (as its metadata counts them)")
    seeds = _episode_seeds(ds, name)
    trajs, held = [], 0
    for i, ep in enumerate(ds.iterate_episodes()):
        if not isinstance(ep.observations, np.ndarray):
            raise DataError(f"{name}, trajectory {i}: field 'observations': moma reads flat array observations, got {type(ep.observations).__name__}")
        held += sum(np.asarray(x).nbytes for x in (ep.observations, ep.actions, ep.rewards, ep.terminations, ep.truncations))
        if held > charged:  # more than the metadata said
            budget.take(held - charged, f"episode {i} (more than its metadata counts)")
            charged = held
        meta = {"source": name, "index": i, "episode_id": int(ep.id)}
        if seeds.get(int(ep.id)) is not None:
            meta["seed"] = seeds[int(ep.id)]
        trajs.append(
            Trajectory(
                obs=ep.observations,
                acts=ep.actions,
                rewards=ep.rewards,
                terminated=bool(ep.terminations[-1]),
                truncated=bool(ep.truncations[-1]) and not bool(ep.terminations[-1]),
                meta=meta,
            )
        )
    env_id = None
    if ds.spec.env_spec is not None:
        env_id = ds.spec.env_spec.id
    return Dataset(trajs, source=name, env_id=env_id, meta={"format": "minari", **_dataset_meta(ds)})


# Bytes a step holds besides its observation and action: a float64 reward, two booleans.
_STEP_BYTES = 10
# The dataset-level fields of Minari's metadata kept in the Dataset's meta.
_META_KEYS = ("dataset_id", "author", "author_email", "algorithm_name", "description", "code_permalink",
              "minari_version", "ref_min_score", "ref_max_score", "requirements")


def _space_bytes(space) -> int:
    """Bytes one element of ``space`` takes as an array (0 for a space moma does not read)."""
    shape, dtype = getattr(space, "shape", None), getattr(space, "dtype", None)
    if shape is None or dtype is None:
        return 0
    return int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize


def _episode_seeds(ds, name: str) -> dict[int, Any]:
    try:
        episodes = list(ds.storage.get_episode_metadata(ds.episode_indices))
    except (KeyError, ValueError, OSError) as err:
        raise DataError(f"{name}: cannot read its episodes' metadata ({err})") from None
    seeds = {}
    for entry in episodes:
        seed = entry.get("seed") if isinstance(entry, dict) else None
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds[int(entry["id"])] = int(seed)
    return seeds


def _dataset_meta(ds) -> dict[str, Any]:
    """Minari's dataset-level metadata as plain JSON data (its sets become sorted lists)."""
    out = {}
    for key in _META_KEYS:
        value = ds.storage.metadata.get(key)
        if isinstance(value, (set, frozenset)):
            value = sorted(map(str, value))
        elif isinstance(value, np.generic):
            value = value.item()
        if value is not None:
            out["minari_id" if key == "dataset_id" else key] = value
    return out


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
