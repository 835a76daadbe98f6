"""The one expert interface of moma.

An expert maps a batch of observations to a batch of actions. Demonstrations are rolled out with
it, DAgger and DAeQuIL ask it to label a learner's states, and its return is the reference line of
every figure. Anything that fits ``Expert`` works: a callable wrapped by ``CallableExpert``, an SB3
model, the paper's 2021 zips, the scripted forest demonstrator, the tabular optimal policy.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from moma.errors import ConfigError, MomaError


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


#: What every refusal of a callable says an expert must accept.
EXPERT_CONTRACT = ("an expert callable takes a batch of observations (n, *observation_shape) and returns a batch "
                   "of actions (n, *action_shape) (discrete: n integers), or takes one observation and returns one action")


class batched:
    """A plain callable as a batched ``obs -> actions`` function, whichever way it was written.

    On the first batch it is called on the batch: when that works and gives one action per row
    (of the action space's shape, when the space is known), it acts on batches from then on.
    Otherwise it is called on the batch's first observation: when that gives one action, it acts
    on one observation and is called row by row (``lambda o: int(o[2] > 0)``). When neither works
    the first call raises a ``ConfigError`` saying what an expert must accept. The choice is made
    once; a batched function is called exactly once per batch, the probe included (a stochastic
    expert draws as it would unwrapped), a per-observation one once more on the first batch.
    """

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], observation_space: gym.Space | None = None,
                 action_space: gym.Space | None = None):
        if isinstance(fn, batched):
            fn = fn.fn
        self.fn, self.observation_space, self.action_space = fn, observation_space, action_space
        self.per_observation: bool | None = None  # decided on the first batch

    def _fits(self, actions: Any, n: int | None) -> bool:
        try:
            a = np.asarray(actions)
        except (TypeError, ValueError):
            return False
        if not (np.issubdtype(a.dtype, np.number) or a.dtype == np.bool_):
            return False
        shape = None if self.action_space is None else tuple(self.action_space.shape)
        if n is None:  # one action
            return a.ndim <= 1 if shape is None else (a.shape == shape or a.size == max(1, int(np.prod(shape))))
        if a.ndim == 0 or len(a) != n:
            return False
        return shape is None or a.shape[1:] == shape or a[0].size == max(1, int(np.prod(shape)))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if self.per_observation is None:
            self.per_observation, first = self._probe(obs)
            if not self.per_observation:
                return np.asarray(first)  # the batch's answer: a batched function is called once per batch
        if self.per_observation:
            return np.stack([np.asarray(self.fn(o)) for o in obs])
        return np.asarray(self.fn(obs))

    def _probe(self, obs: np.ndarray) -> tuple[bool, Any]:
        """(acts on one observation, the batch's answer when it acts on batches)."""
        name = getattr(self.fn, "__qualname__", type(self.fn).__name__)
        try:
            out = self.fn(obs)
            if self._fits(out, len(obs)):
                return False, out
            batch_says = f"on a batch of {len(obs)} it returned shape {np.shape(out)}"
        except MomaError:  # moma's own refusal (a checked label) is an answer, not a shape to guess
            raise
        except Exception as err:  # a per-observation function indexes a batch wrongly: try one observation
            batch_says = f"on a batch of {len(obs)} it raised {type(err).__name__}: {str(err)[:80]}"
        try:
            one = self.fn(obs[0])
        except Exception as err:
            one_says = f"on one observation it raised {type(err).__name__}: {str(err)[:80]}"
        else:
            if self._fits(one, None):
                return True, None
            one_says = f"on one observation it returned shape {np.shape(one)}"
        space = "" if self.action_space is None else f" (action space {self.action_space})"
        raise ConfigError(f"expert {name}: {EXPERT_CONTRACT}{space}; {batch_says}, and {one_says}")

    def __repr__(self) -> str:
        mode = {None: "undecided", True: "per observation", False: "batched"}[self.per_observation]
        return f"batched({getattr(self.fn, '__qualname__', self.fn)!r}, {mode})"


class CallableExpert:
    """Any function as an ``Expert``: obs_batch -> action_batch, or one observation -> one action
    (then called row by row; see ``batched``)."""

    def __init__(
        self,
        fn: Callable[[np.ndarray], np.ndarray],
        observation_space: gym.Space,
        action_space: gym.Space,
        name: str = "callable",
    ):
        self.fn = batched(fn, observation_space, action_space)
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
