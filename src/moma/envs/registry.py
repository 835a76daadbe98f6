"""The environments moma knows, and how to make them.

``make_env(env_id, seed=...)`` builds one environment; ``make_vec_env`` builds vectorised copies for
rollouts and evaluation. Any Gymnasium id works; the registry below adds what moma knows about the
paper's environments: the expert's reference return, the folder of the paper's released experts,
and the expert preset used to train one.

What ``env=`` accepts, everywhere in moma, is defined here too: ``as_env_source`` and
``EnvSource`` (the section at the end).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from moma.errors import ConfigError


@dataclass(frozen=True)
class EnvInfo:
    env_id: str
    description: str
    family: str  # "pybullet", "box2d", "classic", "moma"
    expert_return: float | None = None  # the paper's expert (the README of the paper's data)
    paper_folder: str | None = None  # folder in ../shared/data/paper-experts
    paper_expert_file: str | None = None
    preset: str | None = None  # moma.experts.presets name
    in_paper: bool = False
    expert_obs: str | None = None  # info key the expert reads instead of the observation


ENVS: dict[str, EnvInfo] = {
    info.env_id: info
    for info in [
        EnvInfo("HalfCheetahBulletEnv-v0", "PyBullet half cheetah (obs 26, act 6)", "pybullet", 2154.0,
                "HalfCheetahBulletEnv-v0", "halfcheetah_expert.zip", "sac-bullet", True),
        EnvInfo("AntBulletEnv-v0", "PyBullet ant (obs 28, act 8)", "pybullet", 2585.0,
                "AntBulletEnv-v0", "ant_expert.zip", "sac-bullet", True),
        EnvInfo("HopperBulletEnv-v0", "PyBullet hopper (obs 15, act 3)", "pybullet", 2375.0,
                "HopperBulletEnv-v0", "hopper_expert.zip", "sac-bullet"),
        EnvInfo("Walker2DBulletEnv-v0", "PyBullet walker (obs 22, act 6)", "pybullet", 2274.0,
                "Walker2DBulletEnv-v0", "walker_expert.zip", "sac-bullet"),
        EnvInfo("LunarLander-v3", "Box2D lunar lander, discrete (obs 8, 4 actions)", "box2d", 282.0,
                "LunarLander-v2", "lunarlander_expert.zip", "ppo-lunarlander", True),
        EnvInfo("moma/LunarLanderTruncated-v3", "LunarLander-v3, learner sees 6 dims (legs hidden); "
                "info['full_obs'] has all 8", "box2d", 282.0, "LunarLander-v2", "lunarlander_expert.zip",
                "ppo-lunarlander", True, "full_obs"),
        EnvInfo("moma/Forest-v0", "forest navigation (Appendix D): heading in [0, pi] through 100 trees",
                "moma", 65.0, None, None, None, True),
        EnvInfo("CartPole-v1", "classic cart-pole, discrete (fast tests, demo)", "classic", 500.0,
                "CartPole-v1", "cartpole_expert.zip", "ppo-cartpole"),
        EnvInfo("Pendulum-v1", "classic pendulum swing-up, continuous (fast tests, demo)", "classic", -149.0,
                "Pendulum-v0", "pendulum_expert.zip", "sac-pendulum"),
    ]
}


def _make_truncated_lunar(**kwargs) -> gym.Env:
    from moma.envs.wrappers import TruncateObservation

    return TruncateObservation(gym.make("LunarLander-v3", **kwargs), keep=6)


def _make_forest(**kwargs) -> gym.Env:
    from moma.envs.forest import ForestEnv

    return ForestEnv(**kwargs)


@functools.cache
def register_moma_envs() -> None:
    """Register moma's own ids with Gymnasium and import the PyBullet ids (idempotent)."""
    gym.register("moma/LunarLanderTruncated-v3", entry_point=_make_truncated_lunar, max_episode_steps=1000)
    gym.register("moma/Forest-v0", entry_point=_make_forest, max_episode_steps=200)
    try:
        import pybullet_envs_gymnasium  # noqa: F401  (registers the *BulletEnv-v0 ids)
    except ImportError:  # pragma: no cover - a dependency, but keep other envs usable without it
        pass


def env_info(env_id: str) -> EnvInfo | None:
    return ENVS.get(env_id)


def make_env(env, seed: int | None = None, **kwargs) -> gym.Env:
    """Make one environment from an id (``gymnasium.make(env, **kwargs)``) or anything
    ``moma.envs.as_env_source`` takes (a factory's new copy, an instance lent as is); with
    ``seed``, reset it once with that seed so its spaces are seeded too."""
    register_moma_envs()
    if type(env) is not str:
        made = as_env_source(env, **kwargs).make()
    else:
        try:
            made = gym.make(env, **kwargs)
        except gym.error.Error as err:
            known = ", ".join(ENVS)
            raise ConfigError(f"cannot make environment {env!r}: {err}. moma's environments: {known}") from None
    if seed is not None:
        made.reset(seed=seed)
        made.action_space.seed(seed)
    return made


def make_vec_env(env, n_envs: int, seed: int | None = None, **kwargs) -> gym.vector.SyncVectorEnv:
    """``n_envs`` copies in a SyncVectorEnv with autoreset disabled (callers reset finished copies
    with the seeds they choose, so an episode's seed never depends on how many copies run).
    ``env``: an id (with ``kwargs``), a factory, or an instance when ``n_envs`` is 1."""
    register_moma_envs()
    if n_envs < 1:
        raise ConfigError(f"n_envs must be at least 1, got {n_envs}")
    source = as_env_source(env, **kwargs)
    if n_envs > 1:
        source.need_copies("a vector env", f"{n_envs} copies")
    make_env(source).close()  # fail early with a clear error on a bad id
    vec = gym.vector.SyncVectorEnv([source.make for _ in range(n_envs)], autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    if seed is not None:
        vec.action_space.seed(seed)
    return vec


def env_spaces(env) -> tuple[gym.Space, gym.Space]:
    """The observation and action spaces of an environment (an id's: made once, then cached)."""
    if type(env) is not str:
        return as_env_source(env).spaces()
    return _id_spaces(env)


@functools.cache
def _id_spaces(env_id: str) -> tuple[gym.Space, gym.Space]:
    env = make_env(env_id)
    spaces = (env.observation_space, env.action_space)
    env.close()
    return spaces


def expert_reads(env_id: str, expert) -> str | None:
    """The info key an expert must read instead of the observation, or None.

    On an environment that hides part of the state from the learner (``EnvInfo.expert_obs``, the
    truncated lander), an expert whose observation space is not the learner's (the paper's
    8-dimensional expert) reads ``info["full_obs"]``; a policy trained on the learner's view does not.
    """
    info = ENVS.get(env_id)
    if info is None or info.expert_obs is None:
        return None
    space = getattr(expert, "observation_space", None)
    if space is not None and tuple(space.shape) == tuple(env_spaces(env_id)[0].shape):
        return None
    return info.expert_obs


def paper_expert_path(env_id: str, root=None):
    """Where the paper's released expert for ``env_id`` lies under ``root`` (None when unknown)."""
    from moma.paths import paper_experts_dir

    info = ENVS.get(env_id)
    root = paper_experts_dir() if root is None else root
    if info is None or info.paper_folder is None or root is None:
        return None
    return root / info.paper_folder / info.paper_expert_file


def paper_demos_path(env_id: str, root=None):
    from moma.paths import paper_experts_dir

    info = ENVS.get(env_id)
    root = paper_experts_dir() if root is None else root
    if info is None or info.paper_folder is None or root is None:
        return None
    return root / info.paper_folder / "demos.npz"


def observation_dim(space: gym.Space) -> int:
    if isinstance(space, gym.spaces.Discrete):
        return 1
    return int(np.prod(space.shape))


# -- what env= accepts: an id (with kwargs), an instance, a factory -------------------------------
# What ``env=`` accepts, in one place: an id (with optional ``gymnasium.make`` kwargs), a
# Gymnasium ``Env`` instance, or a factory (a zero-argument callable returning an ``Env``).
#
# ``as_env_source(env)`` turns any of them into an ``EnvSource``. An ``EnvSource`` is a ``str``,
# its display id (what records, presets and the registry read: the id, or the ``spec.id`` of the
# env a factory or an instance is), that also knows how to make the env:
#
# - ``make()``: a new copy (id: ``gymnasium.make(id, **kwargs)``; factory: ``factory()``); for an
#   instance, the instance itself, lent (moma never closes it: its owner does);
# - ``spaces()``: the observation and action spaces;
# - ``copies``: whether several copies can exist at once (False for an instance); ``need_copies``
#   refuses an instance, in one line, where a learner keeps one env open while it makes others;
# - ``record()``: what a saved learner writes down about it; ``rebuildable``: whether that record
#   alone can make the env again (an id and JSON kwargs can; a factory or an instance cannot).
#
# An instance is never replaced by ``gymnasium.make(env.spec.id)``: its wrappers and kwargs
# (``max_episode_steps=50``) would be dropped without a word.

#: What every refusal says ``env=`` accepts.
ACCEPTS = "an environment id (with gymnasium.make kwargs), a gymnasium.Env instance or a factory (a zero-argument callable returning one)"


class _Lent(gym.Wrapper):
    """The user's env, lent to moma: everything passes through but ``close`` (its owner closes it)."""

    def close(self) -> None:
        pass


class EnvSource(str):
    """An environment moma can make copies of; the ``str`` is its display id (see the section's comment)."""

    kind: str  # "id", "factory" or "instance"
    kwargs: dict[str, Any]

    def __new__(cls, name: str, *, kind: str = "id", kwargs: dict | None = None, factory: Callable[[], gym.Env] | None = None,
                instance: gym.Env | None = None):
        self = super().__new__(cls, name)
        self.kind, self.kwargs = kind, dict(kwargs or {})
        self._factory, self._instance, self._spaces = factory, instance, None
        return self

    # -- making copies -----------------------------------------------------------------------------
    @property
    def copies(self) -> bool:
        """Whether several copies can be open at once (an instance is one env)."""
        return self.kind != "instance"

    def need_copies(self, who: str, why: str) -> None:
        """Refuse an instance where ``who`` keeps one env open while it makes others (``why``)."""
        if not self.copies:
            raise ConfigError(f"{who} needs several copies of the environment ({why}), and a gymnasium.Env instance "
                              f"is one: pass a factory (env=lambda: gym.make({str(self)!r}, ...)) or an id with kwargs")

    def make(self) -> gym.Env:
        """A new copy of the env (an instance: the instance itself, which moma does not close)."""
        if self.kind == "instance":
            return _Lent(self._instance)
        if self.kind == "factory":
            return _checked(self._factory(), self._factory)
        return make_env(str(self), **self.kwargs)

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        """(observation space, action space), read once."""
        if self._spaces is None:
            if self.kind == "id" and not self.kwargs:
                self._spaces = _id_spaces(str(self))
            else:
                env = self.make()
                self._spaces = (env.observation_space, env.action_space)
                env.close()
        return self._spaces

    # -- records ------------------------------------------------------------------------------------
    @property
    def rebuildable(self) -> bool:
        """Whether ``record()`` alone makes this env again (an id and JSON kwargs)."""
        if self.kind != "id":
            return False
        try:
            json.dumps(self.kwargs)
        except (TypeError, ValueError):
            return False
        return True

    def record(self) -> dict[str, Any]:
        """What a saved learner writes: ``{"id", "kind", "kwargs"}`` (kwargs only when rebuildable)."""
        return {"id": str(self), "kind": self.kind, "kwargs": self.kwargs if self.rebuildable else None}

    def describe(self) -> str:
        if self.kind == "id":
            extra = ", ".join(f"{k}={v!r}" for k, v in self.kwargs.items())
            return f"{str(self)}({extra})" if extra else str(self)
        return f"{str(self)} ({'an instance' if self.kind == 'instance' else 'a factory'})"

    def __repr__(self) -> str:
        return f"EnvSource({self.describe()})"

    def __reduce__(self):
        return (_rebuild, (str(self), self.kind, self.kwargs, self._factory, self._instance))


def _rebuild(name, kind, kwargs, factory, instance):
    return EnvSource(name, kind=kind, kwargs=kwargs, factory=factory, instance=instance)


def _checked(env: Any, factory: Any) -> gym.Env:
    if not isinstance(env, gym.Env):
        raise ConfigError(f"env: the factory {getattr(factory, '__qualname__', factory)!r} returned a "
                          f"{type(env).__name__}, not a gymnasium.Env")
    return env


def _spec_id(env: gym.Env, what: str) -> str:
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", env), "spec", None)
    if spec is not None and getattr(spec, "id", None):
        return str(spec.id)
    return f"{type(getattr(env, 'unwrapped', env)).__name__} ({what})"


def as_env_source(env: Any, **kwargs: Any) -> EnvSource:
    """``env`` (an id, an ``EnvSource``, a ``gymnasium.Env`` or a factory) as an ``EnvSource``;
    ``kwargs`` (``gymnasium.make``'s) go with an id only."""
    if isinstance(env, EnvSource):
        if kwargs:
            if env.kind != "id":
                raise ConfigError(f"env: kwargs {sorted(kwargs)} go with an environment id, not with a {env.kind}")
            return EnvSource(str(env), kwargs={**env.kwargs, **kwargs})
        return env
    if isinstance(env, str):
        if not env:
            raise ConfigError(f"env: expected {ACCEPTS}, got an empty string")
        return EnvSource(env, kwargs=kwargs)
    if kwargs:
        raise ConfigError(f"env: kwargs {sorted(kwargs)} go with an environment id, not with a {type(env).__name__}")
    if isinstance(env, gym.Env):
        if isinstance(env, gym.vector.VectorEnv):  # pragma: no cover - VectorEnv is not an Env in gymnasium 1.x
            raise ConfigError(f"env: expected {ACCEPTS}, got a vector env")
        return EnvSource(_spec_id(env, "an instance"), kind="instance", instance=env)
    if isinstance(env, gym.vector.VectorEnv):
        raise ConfigError(f"env: expected {ACCEPTS}, got a {type(env).__name__} (a vector env; moma makes its own copies)")
    if callable(env):
        try:
            made = env()
        except TypeError as err:
            raise ConfigError(f"env: expected {ACCEPTS}; calling {getattr(env, '__qualname__', env)!r} with no "
                              f"arguments failed ({err})") from None
        made = _checked(made, env)
        source = EnvSource(_spec_id(made, "from a factory"), kind="factory", factory=env)
        source._spaces = (made.observation_space, made.action_space)
        made.close()
        return source
    raise ConfigError(f"env: expected {ACCEPTS}, got {type(env).__name__}")
