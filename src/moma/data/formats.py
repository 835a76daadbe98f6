"""Reading and writing demonstrations.

Formats:

- **moma** (``.npz``, no pickle): the trajectories concatenated field by field with their lengths,
  a format name and a version, metadata as one JSON string. Written atomically. Safe to load from
  anyone: ``np.load(..., allow_pickle=False)``.
- **paper** (the ``demos.npz`` files released with the paper): one pickled dict per trajectory.
  Unpickling can run arbitrary code, so loading needs ``trusted=True`` (``--trusted`` on the CLI).
  The files hold neither the final observation nor rewards; how each episode ended is inferred
  from the environment's time limit (shorter than the limit: terminated) and marked so in the
  trajectory's metadata.
- **minari** (optional extra, ``moma.data.minari_io``).

``load_demos(path)`` detects the format and raises ``DataError`` naming the file and trajectory
for anything it cannot use.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from moma.data.dataset import Dataset
from moma.data.trajectory import Trajectory
from moma.errors import DataError
from moma.io import atomic_save_npz

FORMAT_NAME = "moma-demos"
FORMAT_VERSION = 1
_FORMAT_KEY = "__moma_format__"

# The paper's files name environments of the old gym; these are today's equivalents.
PAPER_ENV_ALIASES = {"LunarLander-v2": "LunarLander-v3", "Pendulum-v0": "Pendulum-v1"}
# Time limits of the paper's environments, to tell a truncated episode from a terminated one.
TIME_LIMITS = {
    "HalfCheetahBulletEnv-v0": 1000,
    "AntBulletEnv-v0": 1000,
    "HopperBulletEnv-v0": 1000,
    "Walker2DBulletEnv-v0": 1000,
    "LunarLander-v3": 1000,
    "CartPole-v1": 500,
    "Pendulum-v1": 200,
}


def save_demos(dataset: Dataset, path: str | os.PathLike) -> Path:
    """Write ``dataset`` in moma's format, atomically. Returns the path."""
    path = Path(path)
    trajs = dataset.trajectories
    rewards = np.concatenate(
        [t.rewards if t.rewards is not None else np.full(len(t), np.nan) for t in trajs]
    )
    meta = [dict(t.meta) for t in trajs]
    header = {"env_id": dataset.env_id, "meta": dataset.meta}
    atomic_save_npz(
        path,
        **{
            _FORMAT_KEY: np.array(FORMAT_NAME),
            "format_version": np.array(FORMAT_VERSION),
            "header": np.array(json.dumps(header, default=_jsonable)),
            "obs": np.concatenate([t.obs for t in trajs]),
            "obs_lengths": np.array([len(t.obs) for t in trajs], dtype=np.int64),
            "acts": np.concatenate([t.acts for t in trajs]),
            "lengths": np.array([len(t) for t in trajs], dtype=np.int64),
            "rewards": rewards,
            "has_rewards": np.array([t.rewards is not None for t in trajs]),
            "terminated": np.array([t.terminated for t in trajs]),
            "truncated": np.array([t.truncated for t in trajs]),
            "meta": np.array(json.dumps(meta, default=_jsonable)),
        },
    )
    return path


def load_demos(path: str | os.PathLike, trusted: bool = False, env_id: str | None = None) -> Dataset:
    """Load demonstrations from a moma or paper ``.npz`` file, or a Minari dataset.

    ``trusted=True`` allows the paper's pickle-based format. With ``env_id``, every trajectory is
    checked against that environment's observation and action spaces.
    """
    path_str = str(path)
    if path_str.startswith("minari:"):
        from moma.data.minari_io import load_minari

        dataset = load_minari(path_str[len("minari:") :])
    else:
        path = Path(path)
        if not path.exists():
            raise DataError(f"{path}: no such file")
        if path.is_dir():
            raise DataError(f"{path}: is a folder, expected a .npz file (or 'minari:<dataset id>')")
        archive = _open_npz(path, allow_pickle=False)
        with archive:
            keys = set(archive.files)
            if _FORMAT_KEY in keys:
                dataset = _read_moma(archive, path)
            elif "num_trajs" in keys:
                if not trusted:
                    raise DataError(
                        f"{path}: this is the paper's demonstration format, which stores pickled Python "
                        "objects; unpickling can run arbitrary code, so moma loads it only when you trust "
                        "the file: pass trusted=True (CLI: --trusted), or convert it once with "
                        "`moma demos convert --trusted` to moma's pickle-free format"
                    )
                dataset = None
            else:
                raise DataError(
                    f"{path}: not a demonstration file: expected moma's format (key '{_FORMAT_KEY}') or the "
                    f"paper's (key 'num_trajs'), found keys {sorted(keys)[:8]}"
                )
        if dataset is None:
            with _open_npz(path, allow_pickle=True) as archive:
                dataset = _read_paper(archive, path)
    if env_id is not None:
        from moma.envs import env_spaces

        observation_space, action_space = env_spaces(env_id)
        dataset.check_spaces(observation_space, action_space)
    return dataset


def _open_npz(path: Path, allow_pickle: bool):
    try:
        archive = np.load(path, allow_pickle=allow_pickle)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
        raise DataError(f"{path}: truncated or corrupt file, expected a .npz archive ({err})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise DataError(f"{path}: expected a .npz archive of named arrays, got a single array")
    return archive


def _read(archive, path: Path, key: str) -> np.ndarray:
    try:
        return archive[key]
    except KeyError:
        raise DataError(f"{path}: field '{key}' is missing") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
        raise DataError(f"{path}: field '{key}' is truncated or corrupt ({err})") from None


def _read_moma(archive, path: Path) -> Dataset:
    version = int(_read(archive, path, "format_version"))
    if version != FORMAT_VERSION:
        raise DataError(
            f"{path}: field 'format_version' is {version}, this moma reads version {FORMAT_VERSION}"
            + (" (written by a newer moma: upgrade)" if version > FORMAT_VERSION else "")
        )
    try:
        header = json.loads(str(_read(archive, path, "header")))
        metas = json.loads(str(_read(archive, path, "meta")))
    except json.JSONDecodeError as err:
        raise DataError(f"{path}: field 'header' or 'meta' is not valid JSON ({err})") from None
    obs, obs_len = _read(archive, path, "obs"), _read(archive, path, "obs_lengths")
    acts, lengths = _read(archive, path, "acts"), _read(archive, path, "lengths")
    rewards, has_rewards = _read(archive, path, "rewards"), _read(archive, path, "has_rewards")
    terminated, truncated = _read(archive, path, "terminated"), _read(archive, path, "truncated")
    n = len(lengths)
    for name, arr, total in (("obs", obs, obs_len.sum()), ("acts", acts, lengths.sum()), ("rewards", rewards, lengths.sum())):
        if len(arr) != total:
            raise DataError(f"{path}: field '{name}' has {len(arr)} rows, the lengths say {int(total)}")
    for name, arr in (("obs_lengths", obs_len), ("has_rewards", has_rewards), ("terminated", terminated), ("truncated", truncated), ("meta", metas)):
        if len(arr) != n:
            raise DataError(f"{path}: field '{name}' has {len(arr)} entries for {n} trajectories")
    obs_off = np.concatenate([[0], np.cumsum(obs_len)])
    act_off = np.concatenate([[0], np.cumsum(lengths)])
    trajs = []
    for i in range(n):
        meta = dict(metas[i])
        meta["source"], meta["index"] = str(path), i
        trajs.append(
            Trajectory(
                obs=obs[obs_off[i] : obs_off[i + 1]],
                acts=acts[act_off[i] : act_off[i + 1]],
                rewards=rewards[act_off[i] : act_off[i + 1]] if has_rewards[i] else None,
                terminated=bool(terminated[i]),
                truncated=bool(truncated[i]),
                meta=meta,
            )
        )
    return Dataset(trajs, source=str(path), env_id=header.get("env_id"), meta=header.get("meta") or {})


def _read_paper(archive, path: Path) -> Dataset:
    try:
        n = int(_read(archive, path, "num_trajs"))
        raw_env = str(_read(archive, path, "env"))
    except (TypeError, ValueError) as err:
        raise DataError(f"{path}: fields 'num_trajs' and 'env' must be a number and a name ({err})") from None
    if n < 1:
        raise DataError(f"{path}: field 'num_trajs' is {n}, expected at least 1")
    env_id = PAPER_ENV_ALIASES.get(raw_env, raw_env)
    limit = TIME_LIMITS.get(env_id)
    meta = {"format": "paper", "env_in_file": raw_env}
    for key in ("mean_reward", "std_reward"):
        if key in archive.files:
            meta[key] = float(_read(archive, path, key))
    trajs = []
    for i in range(n):
        entry = _read(archive, path, str(i))
        item = entry.item() if isinstance(entry, np.ndarray) and entry.dtype == object and entry.ndim == 0 else entry
        if not isinstance(item, dict) or "states" not in item or "actions" not in item:
            raise DataError(f"{path}, trajectory {i}: expected a dict with 'states' and 'actions', got {type(item).__name__}")
        states, actions = np.asarray(item["states"]), np.asarray(item["actions"])
        length = len(actions)
        ending_known = limit is not None
        trajs.append(
            Trajectory(
                obs=states,
                acts=actions,
                terminated=ending_known and length < limit,
                truncated=ending_known and length >= limit,
                meta={"source": str(path), "index": i, "ending": "inferred from the time limit" if ending_known else "unknown"},
            )
        )
    return Dataset(trajs, source=str(path), env_id=env_id, meta=meta)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
