"""A dataset of trajectories, and what algorithms take from it.

``Dataset`` is an immutable tuple of ``Trajectory`` with the views algorithms need:

- ``pairs()``: flat (s, a) arrays (behavioural cloning, AdVIL, discriminators);
- ``transitions()``: (s, a, s', terminated) for every step whose next observation is known, with
  early termination (an absorbing state: ValueDICE, SAC bootstrapping) kept apart from truncation;
- ``first(k)``: the first k trajectories (the paper's data-size sweeps);
- ``obs_normalizer()`` and ``ActionScaler``: the paper's state normalisation with the expert data and
  actions rescaled to [-1, 1] (Table 11);
- ``MinibatchSampler``: minibatches as tensors by tensor indexing, never per-sample Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
import torch

from moma.data.trajectory import Trajectory, check_against_spaces
from moma.errors import DataError


@dataclass(frozen=True)
class Transitions:
    """Flat transitions. Shapes: obs and next_obs (N, *obs_shape), acts (N, *act_shape) or (N,),
    terminated (N,) bool: s' is terminal (no value after it), truncated (N,) bool: the episode was
    cut after this step (s' is a real state whose value is unknown), traj_index and step (N,)."""

    obs: np.ndarray
    acts: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    traj_index: np.ndarray
    step: np.ndarray

    def __len__(self) -> int:
        return len(self.obs)


class Dataset(Sequence[Trajectory]):
    """An immutable sequence of trajectories with a common observation and action shape."""

    def __init__(
        self,
        trajectories: Sequence[Trajectory],
        source: str | None = None,
        env_id: str | None = None,
        meta: dict | None = None,
    ):
        trajectories = tuple(trajectories)
        if not trajectories:
            raise DataError(f"{source + ': ' if source else ''}a dataset needs at least one trajectory")
        first = trajectories[0]
        for i, traj in enumerate(trajectories):
            if not isinstance(traj, Trajectory):
                raise DataError(f"{source + ', ' if source else ''}trajectory {i}: expected a Trajectory, got {type(traj).__name__}")
            if traj.obs.shape[1:] != first.obs.shape[1:]:
                raise DataError(
                    f"{source + ', ' if source else ''}trajectory {i}: field 'obs': expected observations of shape "
                    f"{first.obs.shape[1:]} like trajectory 0, got {traj.obs.shape[1:]}"
                )
            if traj.acts.shape[1:] != first.acts.shape[1:] or traj.discrete != first.discrete:
                raise DataError(
                    f"{source + ', ' if source else ''}trajectory {i}: field 'acts': expected actions of shape "
                    f"{first.acts.shape[1:]} ({'discrete' if first.discrete else 'continuous'}) like trajectory 0, "
                    f"got {traj.acts.shape[1:]} ({'discrete' if traj.discrete else 'continuous'})"
                )
        self._trajs = trajectories
        self.source = source
        self.env_id = env_id
        self.meta = dict(meta or {})

    # Sequence protocol -------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._trajs)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return Dataset(self._trajs[index], source=self.source, env_id=self.env_id, meta=self.meta)
        return self._trajs[index]

    def __iter__(self) -> Iterator[Trajectory]:
        return iter(self._trajs)

    def __repr__(self) -> str:
        return (
            f"Dataset({len(self)} trajectories, {self.n_steps} steps, obs {self.obs_shape}, "
            f"acts {'discrete' if self.discrete else self.act_shape}, env={self.env_id!r})"
        )

    # Properties --------------------------------------------------------------------------------
    @property
    def trajectories(self) -> tuple[Trajectory, ...]:
        return self._trajs

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return tuple(self._trajs[0].obs.shape[1:])

    @property
    def act_shape(self) -> tuple[int, ...]:
        return tuple(self._trajs[0].acts.shape[1:])

    @property
    def discrete(self) -> bool:
        return self._trajs[0].discrete

    @property
    def n_steps(self) -> int:
        return sum(len(t) for t in self._trajs)

    @property
    def lengths(self) -> np.ndarray:
        return np.array([len(t) for t in self._trajs])

    @property
    def returns(self) -> np.ndarray:
        """Per-trajectory returns (NaN where neither rewards nor a recorded return are known)."""
        return np.array([np.nan if t.ret is None else t.ret for t in self._trajs], dtype=np.float64)

    # Views ---------------------------------------------------------------------------------------
    def first(self, k: int) -> "Dataset":
        """The first k trajectories (the paper trains on the first 5, 10, ... of its demos)."""
        if not 1 <= k <= len(self):
            raise DataError(f"{self.source or 'dataset'}: asked for the first {k} trajectories, it holds {len(self)}")
        return self[:k]

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat (s, a): obs (N, *obs_shape) and acts (N, *act_shape), N = n_steps."""
        obs = np.concatenate([t.obs[: len(t)] for t in self._trajs])
        acts = np.concatenate([t.acts for t in self._trajs])
        return obs, acts

    def initial_obs(self) -> np.ndarray:
        """s_0 of every trajectory: (n_trajectories, *obs_shape)."""
        return np.stack([t.obs[0] for t in self._trajs])

    def transitions(self) -> Transitions:
        """(s, a, s') for every step whose s' is known.

        Within a trajectory s'_t = s_{t+1}. The last step has an s' only when the final observation
        was recorded; for data without it (the paper's released demos) that step is left out of the
        transitions (it is still in ``pairs()``), and ``missing_next_obs()`` says how many.
        """
        obs, acts, nxt, term, trunc, idx, step = [], [], [], [], [], [], []
        for i, t in enumerate(self._trajs):
            n = len(t) if t.has_final_obs else len(t) - 1
            if n == 0:
                continue
            obs.append(t.obs[:n])
            acts.append(t.acts[:n])
            nxt.append(t.obs[1 : n + 1])
            done_here = np.zeros(n, dtype=bool)
            cut_here = np.zeros(n, dtype=bool)
            if t.has_final_obs:
                done_here[-1] = t.terminated
                cut_here[-1] = t.truncated
            term.append(done_here)
            trunc.append(cut_here)
            idx.append(np.full(n, i))
            step.append(np.arange(n))
        if not obs:
            raise DataError(f"{self.source or 'dataset'}: no trajectory has a known next observation")
        return Transitions(*(np.concatenate(x) for x in (obs, acts, nxt, term, trunc, idx, step)))

    def missing_next_obs(self) -> int:
        """How many steps have no recorded s' (one per trajectory without its final observation)."""
        return sum(0 if t.has_final_obs else 1 for t in self._trajs)

    def obs_normalizer(self, eps: float = 1e-8) -> "Normalizer":
        """Mean and std of the observations (the paper normalises states with the expert data)."""
        obs, _ = self.pairs()
        obs = obs.astype(np.float64)
        return Normalizer(obs.mean(axis=0), obs.std(axis=0), eps=eps)

    def check_spaces(self, observation_space, action_space) -> None:
        """Raise ``DataError`` naming the trajectory when any does not fit the environment."""
        for i, traj in enumerate(self._trajs):
            check_against_spaces(traj, observation_space, action_space, index=i, source=self.source)


@dataclass(frozen=True)
class Normalizer:
    """x -> (x - mean) / (std + eps), for numpy arrays and torch tensors alike."""

    mean: np.ndarray
    std: np.ndarray
    eps: float = 1e-8

    def __call__(self, x):
        if isinstance(x, torch.Tensor):
            mean = torch.as_tensor(self.mean, dtype=x.dtype, device=x.device)
            std = torch.as_tensor(self.std, dtype=x.dtype, device=x.device)
            return (x - mean) / (std + self.eps)
        return ((np.asarray(x) - self.mean) / (self.std + self.eps)).astype(np.float32)

    def inverse(self, z):
        if isinstance(z, torch.Tensor):
            mean = torch.as_tensor(self.mean, dtype=z.dtype, device=z.device)
            std = torch.as_tensor(self.std, dtype=z.dtype, device=z.device)
            return z * (std + self.eps) + mean
        return np.asarray(z) * (self.std + self.eps) + self.mean

    def to_dict(self) -> dict:
        return {"mean": np.asarray(self.mean).tolist(), "std": np.asarray(self.std).tolist(), "eps": self.eps}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalizer":
        return cls(np.asarray(d["mean"], dtype=np.float64), np.asarray(d["std"], dtype=np.float64), float(d["eps"]))

    @classmethod
    def identity(cls, shape: tuple[int, ...]) -> "Normalizer":
        return cls(np.zeros(shape), np.ones(shape), eps=0.0)


@dataclass(frozen=True)
class ActionScaler:
    """Affine map between a Box's [low, high] and [-1, 1] (Table 11: actions rescaled to [-1, 1])."""

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self):
        low, high = np.asarray(self.low, dtype=np.float64), np.asarray(self.high, dtype=np.float64)
        if not (np.isfinite(low).all() and np.isfinite(high).all()) or np.any(high <= low):
            raise DataError(f"action rescaling needs finite bounds with high > low, got low={low}, high={high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    @classmethod
    def from_space(cls, space) -> "ActionScaler":
        return cls(space.low, space.high)

    def to_unit(self, a):
        """[low, high] -> [-1, 1]."""
        if isinstance(a, torch.Tensor):
            low = torch.as_tensor(self.low, dtype=a.dtype, device=a.device)
            high = torch.as_tensor(self.high, dtype=a.dtype, device=a.device)
            return 2.0 * (a - low) / (high - low) - 1.0
        return (2.0 * (np.asarray(a) - self.low) / (self.high - self.low) - 1.0).astype(np.float32)

    def from_unit(self, u):
        """[-1, 1] -> [low, high]."""
        if isinstance(u, torch.Tensor):
            low = torch.as_tensor(self.low, dtype=u.dtype, device=u.device)
            high = torch.as_tensor(self.high, dtype=u.dtype, device=u.device)
            return low + (u + 1.0) * 0.5 * (high - low)
        return (self.low + (np.asarray(u) + 1.0) * 0.5 * (self.high - self.low)).astype(np.float32)

    def to_dict(self) -> dict:
        return {"low": self.low.tolist(), "high": self.high.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "ActionScaler":
        return cls(np.asarray(d["low"]), np.asarray(d["high"]))


class MinibatchSampler:
    """Uniform minibatches of aligned tensors, drawn by tensor indexing.

    The arrays become tensors once (float32, integer actions stay int64); ``sample()`` draws
    ``batch_size`` indices with replacement from a seeded ``torch.Generator`` and indexes every
    field at once. Shapes: each field (N, ...) -> (batch_size, ...).
    """

    def __init__(self, arrays: dict[str, np.ndarray | torch.Tensor], batch_size: int, seed: int = 0, device: str = "cpu"):
        if batch_size < 1:
            raise DataError(f"batch_size must be at least 1, got {batch_size}")
        lengths = {name: len(a) for name, a in arrays.items()}
        if len(set(lengths.values())) != 1:
            raise DataError(f"minibatch fields must have the same length, got {lengths}")
        self.n = next(iter(lengths.values()))
        if self.n == 0:
            raise DataError("cannot sample minibatches from zero rows")
        self.batch_size = batch_size
        self.tensors = {name: _as_tensor(a, device) for name, a in arrays.items()}
        self.generator = torch.Generator(device=device)
        self.generator.manual_seed(seed)
        self.device = device

    def sample(self) -> dict[str, torch.Tensor]:
        idx = torch.randint(self.n, (self.batch_size,), generator=self.generator, device=self.device)
        return {name: t.index_select(0, idx) for name, t in self.tensors.items()}

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])


def _as_tensor(a, device: str) -> torch.Tensor:
    if isinstance(a, torch.Tensor):
        return a.to(device)
    a = np.asarray(a)
    if np.issubdtype(a.dtype, np.integer):
        return torch.as_tensor(a, dtype=torch.int64, device=device)
    if a.dtype == bool:
        return torch.as_tensor(a, dtype=torch.bool, device=device)
    return torch.as_tensor(a, dtype=torch.float32, device=device)
