"""The one expert interface of moma.

An expert maps a batch of observations to a batch of actions. Demonstrations are rolled out with
it, DAgger and DAeQuIL ask it to label a learner's states, and its return is the reference line of
every figure. Anything that fits ``Expert`` works: a callable wrapped by ``CallableExpert``, an SB3
model, the paper's 2021 zips, the scripted forest demonstrator, the tabular optimal policy.
"""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np


@runtime_checkable
class Expert(Protocol):
    """Actions for a batch of observations.

    ``act(obs)`` takes obs of shape (n, *observation_space.shape) and returns actions of shape
    (n, *action_space.shape) (discrete: (n,) integers). ``deterministic=True`` is the default;
    a stochastic expert may honour ``deterministic=False`` and draws from ``rng``.
    """

    observation_space: gym.Space
    action_space: gym.Space

    def act(
        self,
        obs: np.ndarray,
        deterministic: bool = True,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray: ...


class CallableExpert:
    """Any function obs_batch -> action_batch as an ``Expert``."""

    def __init__(
        self,
        fn: Callable[[np.ndarray], np.ndarray],
        observation_space: gym.Space,
        action_space: gym.Space,
        name: str = "callable",
    ):
        self.fn = fn
        self.observation_space = observation_space
        self.action_space = action_space
        self.name = name

    def act(self, obs, deterministic=True, rng=None):
        obs = np.asarray(obs)
        single = obs.shape == self.observation_space.shape
        batch = obs[None] if single else obs
        actions = np.asarray(self.fn(batch))
        return actions[0] if single else actions

    def __repr__(self) -> str:
        return f"CallableExpert({self.name})"
