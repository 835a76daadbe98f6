"""moma's saved policy: one file, one call to load, SB3's ``predict``.

A ``MomaPolicy`` is an MLP with what it needs around it: the observation normaliser it was trained
with, the action rescaling from [-1, 1] to the environment's bounds, and the spaces. It offers
SB3's ``predict(obs, state, episode_start, deterministic)`` (so SB3's ``evaluate_policy`` and
friends accept it) and moma's ``Expert.act`` (so a trained learner can label states or roll out
demonstrations). Saved as a zip holding ``policy.json`` and ``weights.pt`` (a plain state dict,
loaded with ``weights_only=True``: no pickle).

Heads (``head``):
- ``"deterministic"``: continuous action = squash(net(obs)) in [-1, 1], then rescaled;
- ``"categorical"``: discrete action = argmax of logits (or a sample when not deterministic);
- ``"gaussian"``: continuous; the net outputs the mean, a state-independent ``log_std`` parameter
  gives the spread (used when not deterministic).
``squash`` is ``"tanh"``, ``"clamp_tanh"`` (tanh of the mean clipped to [-2, 2]: the paper's gSDE
SAC experts) or ``"none"``.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from moma.data.dataset import ActionScaler, Normalizer
from moma.errors import DataError
from moma.files import open_regular, open_zip, read_member, read_weights
from moma.io import atomic_write_bytes
from moma.nets import mlp

POLICY_FORMAT = "moma-policy"
POLICY_VERSION = 1


class MomaPolicy(nn.Module):
    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        hidden: tuple[int, ...] = (256, 256),
        activation: str = "relu",
        head: str | None = None,
        squash: str = "tanh",
        obs_normalizer: Normalizer | None = None,
        rescale_actions: bool = True,
        meta: dict | None = None,
    ):
        super().__init__()
        self.observation_space = observation_space
        self.action_space = action_space
        discrete = isinstance(action_space, gym.spaces.Discrete)
        self.head = head or ("categorical" if discrete else "deterministic")
        if discrete != (self.head == "categorical"):
            raise ValueError(f"head {self.head!r} does not fit action space {action_space}")
        if squash not in ("tanh", "clamp_tanh", "none"):
            raise ValueError(f"squash must be 'tanh', 'clamp_tanh' or 'none', got {squash!r}")
        self.obs_dim = int(np.prod(observation_space.shape)) if observation_space.shape else 1
        self.act_dim = int(action_space.n) if discrete else int(np.prod(action_space.shape))
        self.hidden, self.activation, self.squash = tuple(hidden), activation, squash
        self.net = mlp(self.obs_dim, self.act_dim, hidden, activation)
        if self.head == "gaussian":
            self.log_std = nn.Parameter(torch.zeros(self.act_dim))
        self.obs_normalizer = obs_normalizer
        self.scaler = (
            ActionScaler.from_space(action_space)
            if (not discrete and rescale_actions and np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all())
            else None
        )
        self.meta = dict(meta or {})

    # torch API --------------------------------------------------------------------------------
    def prepare(self, obs: torch.Tensor) -> torch.Tensor:
        """Flatten and normalise: (n, *obs_shape) -> (n, obs_dim)."""
        obs = obs.reshape(obs.shape[0], -1).float()
        if self.obs_normalizer is not None:
            obs = self.obs_normalizer(obs)
        return obs

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw network output on prepared observations: logits, or the pre-squash mean."""
        return self.net(obs)

    def unit_action(self, raw: torch.Tensor) -> torch.Tensor:
        """Continuous heads: the action in [-1, 1] (before rescaling to the env's bounds)."""
        if self.squash == "tanh":
            return torch.tanh(raw)
        if self.squash == "clamp_tanh":
            return torch.tanh(raw.clamp(-2.0, 2.0))
        return raw

    # numpy API (SB3's predict and moma's Expert.act) -----------------------------------------
    @torch.no_grad()
    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        obs = np.asarray(obs)
        single = obs.ndim == len(self.observation_space.shape)
        batch = torch.as_tensor(obs[None] if single else obs, dtype=torch.float32)
        raw = self.forward(self.prepare(batch))
        if self.head == "categorical":
            if deterministic:
                actions = raw.argmax(-1).numpy()
            else:
                probs = torch.softmax(raw, -1).numpy().astype(np.float64)
                rng = rng or np.random.default_rng()
                u = rng.random((len(probs), 1))
                actions = (probs.cumsum(-1) < u).sum(-1).clip(max=self.act_dim - 1)
            actions = actions.astype(np.int64)
        else:
            if self.head == "gaussian" and not deterministic:
                rng = rng or np.random.default_rng()
                raw = raw + torch.as_tensor(rng.standard_normal(raw.shape), dtype=raw.dtype) * self.log_std.exp()
            unit = self.unit_action(raw).numpy()
            actions = self.scaler.from_unit(unit) if self.scaler is not None else unit.astype(np.float32)
            # like SB3's predict: the action sent to the env lies inside its bounds
            actions = np.clip(actions.reshape(len(actions), -1), self.action_space.low.reshape(-1), self.action_space.high.reshape(-1))
            actions = actions.reshape((len(actions), *self.action_space.shape))
        return actions[0] if single else actions

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """SB3's signature: returns (actions, state); moma policies keep no recurrent state."""
        return self.act(observation, deterministic=deterministic), None

    # saving -----------------------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        return {
            "format": POLICY_FORMAT,
            "format_version": POLICY_VERSION,
            "observation_space": space_to_dict(self.observation_space),
            "action_space": space_to_dict(self.action_space),
            "hidden": list(self.hidden),
            "activation": self.activation,
            "head": self.head,
            "squash": self.squash,
            "obs_normalizer": None if self.obs_normalizer is None else self.obs_normalizer.to_dict(),
            "rescale_actions": self.scaler is not None,
            "meta": self.meta,
        }

    def save(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        weights = io.BytesIO()
        torch.save(self.state_dict(), weights)
        archive = io.BytesIO()
        with zipfile.ZipFile(archive, "w") as zf:
            zf.writestr("policy.json", json.dumps(self.config(), indent=2, default=_jsonable))
            zf.writestr("weights.pt", weights.getvalue())
        atomic_write_bytes(path, archive.getvalue())
        return path

    def __repr__(self) -> str:
        return f"MomaPolicy(head={self.head}, obs={self.obs_dim}, act={self.act_dim}, hidden={self.hidden})"


def load_policy(path: str | os.PathLike) -> MomaPolicy:
    """Load a policy saved by ``MomaPolicy.save`` (no pickle involved)."""
    path = Path(path)
    expected = "a moma policy (a zip with policy.json and weights.pt)"
    with open_regular(path, expected=expected) as handle, open_zip(handle, path, expected) as zf:
        raw = read_member(zf, path, "policy.json", limit=64 << 20)
        state = read_weights(zf, path, "weights.pt")
    try:
        config = json.loads(raw)
    except (ValueError, RecursionError) as err:
        raise DataError(f"{path}: not a moma policy: policy.json is not valid JSON ({str(err)[:80]})") from None
    if not isinstance(config, dict):
        raise DataError(f"{path}: not a moma policy: policy.json is not a JSON object")
    if config.get("format") != POLICY_FORMAT:
        raise DataError(f"{path}: field 'format' is {config.get('format')!r}, expected {POLICY_FORMAT!r}")
    if config.get("format_version") != POLICY_VERSION:
        raise DataError(f"{path}: field 'format_version' is {config.get('format_version')}, this moma reads {POLICY_VERSION}")
    try:
        norm = config["obs_normalizer"]
        policy = MomaPolicy(
            space_from_dict(config["observation_space"]),
            space_from_dict(config["action_space"]),
            hidden=tuple(int(h) for h in config["hidden"]),
            activation=config["activation"],
            head=config["head"],
            squash=config["squash"],
            obs_normalizer=None if norm is None else Normalizer.from_dict(norm),
            rescale_actions=config["rescale_actions"],
            meta=config.get("meta"),
        )
    except KeyError as err:
        raise DataError(f"{path}: policy.json: field {err} is missing") from None
    except (TypeError, ValueError, AttributeError) as err:
        raise DataError(f"{path}: policy.json does not describe a policy moma can build ({err})") from None
    try:
        policy.load_state_dict(state)
    except RuntimeError as err:
        raise DataError(f"{path}: weights.pt does not fit the network policy.json describes ({str(err).splitlines()[-1].strip()})") from None
    policy.eval()
    return policy


def space_to_dict(space: gym.Space) -> dict:
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "low": space.low.tolist(), "high": space.high.tolist(), "dtype": str(space.dtype)}
    raise ValueError(f"moma policies support Box and Discrete spaces, got {space}")


def space_from_dict(d: dict) -> gym.Space:
    if d["type"] == "Discrete":
        return gym.spaces.Discrete(d["n"], start=d.get("start", 0))
    if d["type"] == "Box":
        low = np.array(d["low"], dtype=d["dtype"])
        high = np.array(d["high"], dtype=d["dtype"])
        return gym.spaces.Box(low, high, dtype=d["dtype"])
    raise DataError(f"unknown space type {d['type']!r}")


def _jsonable(obj):
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
