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
    base = array
    while isinstance(base, np.ndarray):
        base = base.base
    if isinstance(base, bytes) and not array.flags.writeable:
        return array  # a view of immutable bytes (a file's data, as loaded): nothing can change it, no copy needed
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode, validated when built.

    Shapes: ``obs`` (T + 1, *obs_shape) when the final observation is known, else (T, *obs_shape);
    ``acts`` (T, *act_shape) for continuous actions or (T,) integers for discrete ones;
    ``rewards`` (T,) or None. Arrays are copied and made read-only (a read-only view of immutable
    ``bytes``, as ``load_demos`` gives, is kept as it is: a file's data is not held twice).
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

    Checks the observation shape, the action shape, that discrete actions and discrete states lie
    in range, and that continuous actions lie within the Box's finite bounds, up to
    ``BOUND_TOLERANCE`` (float rounding: an action of 1.0000001 on [-1, 1] is the bound).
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
        _check_discrete(traj.obs, observation_space, "obs", "state", where)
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
        _check_discrete(acts, action_space, "acts", "action", where)
    elif isinstance(action_space, gym.spaces.Box):
        expected = tuple(action_space.shape)
        if tuple(traj.acts.shape[1:]) != expected:
            raise DataError(
                f"{where}field 'acts': expected actions of shape {expected} for this environment, "
                f"got {tuple(traj.acts.shape[1:])}"
            )
        _check_bounds(traj.acts, action_space, where)


#: How far past a Box bound a continuous action may lie (relative to the bound, at least 1e-5):
#: float32 rounding of a squashed action, never a value the environment would not take.
BOUND_TOLERANCE = 1e-5


def _check_discrete(values: np.ndarray, space, name: str, what: str, where: str) -> None:
    lo, hi = int(space.start), int(space.start + space.n - 1)
    bad = np.flatnonzero((values < lo) | (values > hi))
    if bad.size:
        raise DataError(
            f"{where}field '{name}': discrete {what} {int(values[bad[0]])} at step {int(bad[0])} is out of "
            f"range, expected {lo}..{hi}"
        )


def _check_bounds(acts: np.ndarray, space, where: str) -> None:
    low = np.broadcast_to(np.asarray(space.low, dtype=np.float64), space.shape)
    high = np.broadcast_to(np.asarray(space.high, dtype=np.float64), space.shape)
    values = acts.astype(np.float64)
    below = values < low - BOUND_TOLERANCE * np.maximum(1.0, np.abs(low))
    above = values > high + BOUND_TOLERANCE * np.maximum(1.0, np.abs(high))
    bad = np.argwhere(below | above)
    if len(bad):
        step, element = int(bad[0][0]), tuple(int(b) for b in bad[0][1:])
        value = float(values[tuple(bad[0])])
        side = f"below the low bound {low[element]:g}" if below[tuple(bad[0])] else f"above the high bound {high[element]:g}"
        raise DataError(
            f"{where}field 'acts': action {value:g} at step {step}"
            + (f", element {element}" if element else "")
            + f" is {side} of the action space [{low[element]:g}, {high[element]:g}]"
        )

