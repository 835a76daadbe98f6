"""What ``env=`` accepts, in one place: an id (with optional ``gymnasium.make`` kwargs), a
Gymnasium ``Env`` instance, or a factory (a zero-argument callable returning an ``Env``).

``as_env_source(env)`` turns any of them into an ``EnvSource``. An ``EnvSource`` is a ``str``,
its display id (what records, presets and the registry read: the id, or the ``spec.id`` of the
env a factory or an instance is), that also knows how to make the env:

- ``make()``: a new copy (id: ``gymnasium.make(id, **kwargs)``; factory: ``factory()``); for an
  instance, the instance itself, lent (moma never closes it: its owner does);
- ``spaces()``: the observation and action spaces;
- ``copies``: whether several copies can exist at once (False for an instance); ``need_copies``
  refuses an instance, in one line, where a learner keeps one env open while it makes others;
- ``record()``: what a saved learner writes down about it; ``rebuildable``: whether that record
  alone can make the env again (an id and JSON kwargs can; a factory or an instance cannot).

An instance is never replaced by ``gymnasium.make(env.spec.id)``: its wrappers and kwargs
(``max_episode_steps=50``) would be dropped without a word.
"""

from __future__ import annotations

import json
from typing import Any, Callable

import gymnasium as gym

from moma.errors import ConfigError

#: What every refusal says ``env=`` accepts.
ACCEPTS = "an environment id (with gymnasium.make kwargs), a gymnasium.Env instance or a factory (a zero-argument callable returning one)"


class _Lent(gym.Wrapper):
    """The user's env, lent to moma: everything passes through but ``close`` (its owner closes it)."""

    def close(self) -> None:
        pass


class EnvSource(str):
    """An environment moma can make copies of; the ``str`` is its display id (see the module docstring)."""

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
        from moma.envs.registry import make_env

        return make_env(str(self), **self.kwargs)

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        """(observation space, action space), read once."""
        if self._spaces is None:
            if self.kind == "id" and not self.kwargs:
                from moma.envs.registry import env_spaces

                self._spaces = env_spaces(str(self))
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
