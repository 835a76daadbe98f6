"""Stable-Baselines3 models as moma experts, and loading SB3 zips without knowing their class."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from moma.errors import DataError

ALGOS = ("SAC", "PPO", "DQN", "TD3", "A2C")


class SB3Expert:
    """An SB3 model behind moma's ``Expert`` interface (``act`` calls ``model.predict``)."""

    def __init__(self, model, name: str = "sb3"):
        self.model = model
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.name = name

    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        actions, _ = self.model.predict(np.asarray(obs), deterministic=deterministic)
        return actions

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(observation, state, episode_start, deterministic)

    def __repr__(self) -> str:
        return f"SB3Expert({type(self.model).__name__}, {self.name})"


def sb3_algo_of(path: str | os.PathLike) -> str:
    """The algorithm of an SB3 zip, read from its JSON ``data`` entry (nothing is unpickled)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as err:
        raise DataError(f"{path}: not a Stable-Baselines3 model zip ({err})") from None
    meta = Path(path).with_name("expert.json")  # written by moma's train_expert
    if meta.exists():
        algo = json.loads(meta.read_text()).get("algo")
        if algo in ALGOS:
            return algo
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for algo in ALGOS:
        if f".{algo.lower()}." in module:
            return algo
    # ActorCriticPolicy lives in common.policies: tell the algorithms apart by their own settings
    for key, algo in (("target_entropy", "SAC"), ("exploration_fraction", "DQN"), ("policy_delay", "TD3"), ("n_epochs", "PPO")):
        if key in data:
            return algo
    raise DataError(f"{path}: cannot tell which SB3 algorithm wrote this model (policy module {module!r})")


def load_sb3_expert(path: str | os.PathLike, env_id: str | None = None) -> SB3Expert:
    """Load an SB3 zip written by a current SB3 (SB3's loader unpickles parts of it: load only
    models you made or trust)."""
    import stable_baselines3 as sb3

    path = Path(path)
    algo = sb3_algo_of(path)
    model = getattr(sb3, algo).load(path, device="cpu")
    return SB3Expert(model, name=path.name)
