"""The tabular expert: an exact (T, S, A) policy behind moma's ``Expert`` interface.

``TabularExpert.optimal(mdp)`` is the optimal policy by dynamic programming. A finite-horizon
optimum generally depends on t: with ``include_time=True`` the expert reads t from the
observation t * S + s of ``TabularEnv(include_time=True)``. With ``include_time=False`` (state-only
observations) the expert needs a *stationary* optimal policy: one action per state that is
optimal at every step; ``optimal`` finds one when it exists and raises ``ConfigError`` otherwise.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from moma.errors import ConfigError
from moma.tabular.mdp import TabularMDP, as_policy, deterministic_policy, optimal_policy
from moma.tabular.gym_env import decode_observation


class TabularExpert:
    """Acts by a tabular policy pi[t, s, a]; fits ``moma.experts.base.Expert``."""

    def __init__(self, mdp: TabularMDP, policy, include_time: bool = False, name: str = "tabular"):
        self.mdp = mdp
        self.policy = as_policy(policy, mdp)
        self.include_time = bool(include_time)
        if not include_time and not np.allclose(self.policy, self.policy[:1]):
            raise ConfigError("a non-stationary policy needs include_time=True (t in the observation)")
        self.observation_space = gym.spaces.Discrete(mdp.T * mdp.S if include_time else mdp.S)
        self.action_space = gym.spaces.Discrete(mdp.A)
        self.name = name

    @classmethod
    def optimal(cls, mdp: TabularMDP, include_time: bool = False, atol: float = 1e-9) -> "TabularExpert":
        """The DP-optimal policy; stationary when include_time is False (see the module docstring)."""
        pi, Q, _ = optimal_policy(mdp)
        if include_time:
            return cls(mdp, pi, include_time=True, name="optimal")
        # a in s is optimal at step t when Q*_t(s, a) >= max_a' Q*_t(s, a') - atol
        good = np.all(Q >= Q.max(-1, keepdims=True) - atol, axis=0)  # (S, A): optimal at every t
        if not np.all(good.any(-1)):
            s = int(np.flatnonzero(~good.any(-1))[0])
            raise ConfigError(
                f"no stationary optimal policy: in state {s} no action is optimal at every step; "
                "use include_time=True (TabularEnv(include_time=True))"
            )
        return cls(mdp, deterministic_policy(good.argmax(-1), mdp), include_time=False, name="optimal")

    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (n,) for observations (n,); a scalar observation gives a scalar action.

        deterministic: the most probable action (lowest index on ties); otherwise a ~ pi(. | t, s)
        drawn with ``rng`` (a fresh default generator when None).
        """
        obs = np.asarray(obs)
        single = obs.ndim == 0
        obs = np.atleast_1d(obs).astype(np.int64)
        if np.any(obs < 0) or np.any(obs >= self.observation_space.n):
            raise ConfigError(f"observations must lie in [0, {self.observation_space.n})")
        t, s = decode_observation(obs, self.mdp, self.include_time)
        probs = self.policy[0 if t is None else t, s]  # (n, A)
        if deterministic:
            actions = probs.argmax(-1)
        else:
            rng = np.random.default_rng() if rng is None else rng
            u = rng.random(len(obs))[:, None]
            actions = np.minimum((probs.cumsum(-1) < u).sum(-1), self.mdp.A - 1)
        return actions[0] if single else actions

    def __repr__(self) -> str:
        return f"TabularExpert({self.name}, {self.mdp.name}, include_time={self.include_time})"
