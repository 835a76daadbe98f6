"""Environment wrappers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class TruncateObservation(gym.ObservationWrapper):
    """The learner sees only the first ``keep`` dimensions; the full state stays readable.

    The paper's LunarLander experiment removes the last two dimensions (the leg contacts) from what
    the policy sees. The expert (and DAeQuIL's discriminator) may still read the full state: it is
    ``info["full_obs"]`` after every reset and step, and ``self.full_obs`` on the wrapper.
    """

    def __init__(self, env: gym.Env, keep: int):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"TruncateObservation needs a flat Box observation space, got {space}")
        if not 0 < keep < space.shape[0]:
            raise ValueError(f"keep must lie in 1..{space.shape[0] - 1}, got {keep}")
        self.keep = keep
        self.full_observation_space = space
        self.observation_space = gym.spaces.Box(space.low[:keep], space.high[:keep], dtype=space.dtype)
        self.full_obs: np.ndarray | None = None

    def observation(self, observation):
        self.full_obs = np.asarray(observation)
        return self.full_obs[: self.keep]

    def reset(self, **kwargs):
        obs, info = super().reset(**kwargs)
        info["full_obs"] = self.full_obs
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["full_obs"] = self.full_obs
        return obs, reward, terminated, truncated, info
