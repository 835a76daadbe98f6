"""The validated, immutable trajectory type.

A trajectory of T steps holds the observations s_0..s_{T-1} (and s_T when the final observation is
known), the actions a_0..a_{T-1}, optionally the rewards r_0..r_{T-1}, how it ended (``terminated``:
the MDP reached a terminal state, so no future reward follows; ``truncated``: a time limit or the
recorder stopped it, so the future is unknown, not zero), and free-form metadata (seed, return,
source). Algorithms that bootstrap (ValueDICE's absorbing states, SAC-based learners) must keep
the two endings apart, which is why they are separate flags.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from moma.errors import DataError


def _where(source: str | None, index: int | None) -> str:
    parts = []
    if source:
        parts.append(str(source))
    if index is not None:
        parts.append(f"trajectory {index}")
    return ", ".join(parts) + ": " if parts else ""


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode, validated when built.

    Shapes: ``obs`` (T + 1, *obs_shape) when the final observation is known, else (T, *obs_shape);
    ``acts`` (T, *act_shape) for continuous actions or (T,) integers for discrete ones;
    ``rewards`` (T,) or None. Arrays are copied and made read-only.
    """

    obs: np.ndarray
    acts: np.ndarray
    rewards: np.ndarray | None = None
    terminated: bool = False
    truncated: bool = False
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        source = self.meta.get("source") if isinstance(self.meta, Mapping) else None
        index = self.meta.get("index") if isinstance(self.meta, Mapping) else None
        where = _where(source, index)
        obs, acts = np.asarray(self.obs), np.asarray(self.acts)
        if acts.ndim == 0 or len(acts) == 0:
            raise DataError(f"{where}empty trajectory: expected at least one action, got acts of shape {acts.shape}")
        T = len(acts)
        if obs.ndim == 0 or len(obs) not in (T, T + 1):
            raise DataError(
                f"{where}field 'obs': expected {T} or {T + 1} observations for {T} actions, "
                f"got shape {obs.shape}"
            )
        if not np.issubdtype(obs.dtype, np.number) or not np.issubdtype(acts.dtype, np.number):
            raise DataError(f"{where}fields 'obs' and 'acts' must be numeric, got {obs.dtype} and {acts.dtype}")
        _check_finite(obs, "obs", where)
        _check_finite(acts, "acts", where)
        rewards = None
        if self.rewards is not None:
            rewards = np.asarray(self.rewards, dtype=np.float64)
            if rewards.shape != (T,):
                raise DataError(f"{where}field 'rewards': expected shape ({T},), got {rewards.shape}")
            _check_finite(rewards, "rewards", where)
        if self.terminated and self.truncated:
            raise DataError(f"{where}an episode is either terminated or truncated, not both")
        object.__setattr__(self, "obs", _frozen(obs))
        object.__setattr__(self, "acts", _frozen(acts))
        object.__setattr__(self, "rewards", None if rewards is None else _frozen(rewards))
        object.__setattr__(self, "terminated", bool(self.terminated))
        object.__setattr__(self, "truncated", bool(self.truncated))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    def __len__(self) -> int:
        return len(self.acts)

    @property
    def has_final_obs(self) -> bool:
        return len(self.obs) == len(self.acts) + 1

    @property
    def discrete(self) -> bool:
        return np.issubdtype(self.acts.dtype, np.integer)

    @property
    def ret(self) -> float | None:
        """The return: the sum of rewards when stored, else ``meta['return']`` when recorded."""
        if self.rewards is not None:
            return float(self.rewards.sum())
        value = self.meta.get("return")
        return None if value is None else float(value)

    def replace(self, **changes: Any) -> "Trajectory":
        fields = dict(
            obs=self.obs,
            acts=self.acts,
            rewards=self.rewards,
            terminated=self.terminated,
            truncated=self.truncated,
            meta=dict(self.meta),
        )
        fields.update(changes)
        return Trajectory(**fields)


def _check_finite(array: np.ndarray, name: str, where: str) -> None:
    if np.issubdtype(array.dtype, np.floating) and not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        value = array[tuple(bad)]
        raise DataError(
            f"{where}field '{name}': expected finite values, found {value} at step {int(bad[0])}"
            + (f", element {tuple(int(b) for b in bad[1:])}" if len(bad) > 1 else "")
        )


def check_against_spaces(
    traj: Trajectory,
    observation_space,
    action_space,
    index: int | None = None,
    source: str | None = None,
) -> None:
    """Raise ``DataError`` when a trajectory does not fit an environment's spaces.

    Checks the observation shape, the action shape, and for discrete actions that every action
    lies in range. Continuous actions outside the Box bounds are allowed (experts often emit
    unclipped actions) but must have the right shape.
    """
    import gymnasium as gym

    where = _where(source, index if index is not None else traj.meta.get("index"))
    if isinstance(observation_space, gym.spaces.Box):
        expected = tuple(observation_space.shape)
        if tuple(traj.obs.shape[1:]) != expected:
            raise DataError(
                f"{where}field 'obs': expected observations of shape {expected} for this environment, "
                f"got {tuple(traj.obs.shape[1:])}"
            )
    elif isinstance(observation_space, gym.spaces.Discrete):
        if traj.obs.ndim != 1:
            raise DataError(f"{where}field 'obs': expected integer states (shape (T,)), got {traj.obs.shape}")
    if isinstance(action_space, gym.spaces.Discrete):
        acts = traj.acts
        if acts.ndim != 1 or not np.issubdtype(acts.dtype, np.integer):
            if acts.ndim == 1 and np.all(np.equal(np.mod(acts, 1), 0)):
                acts = acts.astype(np.int64)
            else:
                raise DataError(
                    f"{where}field 'acts': expected integer actions of shape (T,) for {action_space}, "
                    f"got {traj.acts.dtype} of shape {traj.acts.shape}"
                )
        lo, hi = int(action_space.start), int(action_space.start + action_space.n - 1)
        bad = np.flatnonzero((acts < lo) | (acts > hi))
        if bad.size:
            raise DataError(
                f"{where}field 'acts': discrete action {int(acts[bad[0]])} at step {int(bad[0])} is out of "
                f"range, expected {lo}..{hi}"
            )
    elif isinstance(action_space, gym.spaces.Box):
        expected = tuple(action_space.shape)
        if tuple(traj.acts.shape[1:]) != expected:
            raise DataError(
                f"{where}field 'acts': expected actions of shape {expected} for this environment, "
                f"got {tuple(traj.acts.shape[1:])}"
            )

