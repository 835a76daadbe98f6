"""A Gymnasium environment over any ``TabularMDP``, so deep algorithms run where the answer is known.

Observations and actions are ``Discrete``. The episode is truncated (not terminated) after T
steps, as a finite-horizon MDP has no terminal state. Optimal finite-horizon policies depend on
t, so ``include_time=True`` makes the observation t * S + s (``Discrete(T * S)``); the default
observation is the state alone (``Discrete(S)``). ``info`` always carries ``"t"`` and ``"state"``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from moma.errors import ConfigError
from moma.tabular.mdp import TabularMDP


class TabularEnv(gym.Env):
    """``gym.Env`` over a tabular MDP: reset(seed=...) draws s_0 ~ init, step draws s' ~ P[s, a]."""

    metadata = {"render_modes": []}

    def __init__(self, mdp: TabularMDP, include_time: bool = False):
        if not isinstance(mdp, TabularMDP):
            raise ConfigError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
        self.mdp = mdp
        self.include_time = bool(include_time)
        n_obs = mdp.T * mdp.S if include_time else mdp.S
        self.observation_space = gym.spaces.Discrete(n_obs)
        self.action_space = gym.spaces.Discrete(mdp.A)
        self._s: int | None = None
        self._t = 0

    def _obs(self) -> int:
        return self._t * self.mdp.S + self._s if self.include_time else self._s

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._s = int(self.np_random.choice(self.mdp.S, p=self.mdp.init))
        return self._obs(), {"t": 0, "state": self._s}

    def step(self, action):
        if self._s is None:
            raise RuntimeError("call reset() before step()")
        if self._t >= self.mdp.T:
            raise RuntimeError("the episode is over (truncated at T): call reset()")
        a = int(action)
        if not self.action_space.contains(a):
            raise ConfigError(f"action {action!r} is not in Discrete({self.mdp.A})")
        reward = float(self.mdp.r[self._s, a])
        self._s = int(self.np_random.choice(self.mdp.S, p=self.mdp.P[self._s, a]))
        self._t += 1
        truncated = self._t >= self.mdp.T
        # After the last decision the observation's t would be T, outside Discrete(T * S): the
        # final observation repeats step T - 1's time index (it is never acted on).
        t_obs = min(self._t, self.mdp.T - 1)
        obs = t_obs * self.mdp.S + self._s if self.include_time else self._s
        return obs, reward, False, truncated, {"t": self._t, "state": self._s}


def decode_observation(obs, mdp: TabularMDP, include_time: bool):
    """(t, s) integer arrays from observations (t = None when the observation has no time)."""
    obs = np.asarray(obs, dtype=np.int64)
    if include_time:
        return obs // mdp.S, obs % mdp.S
    return None, obs
