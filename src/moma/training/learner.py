"""The one shape of every moma learner, and the callbacks it calls while it learns.

Every algorithm (BC, ValueDICE, AdVIL offline; GAIL, SQIL, AdRIL online; DAgger, DAeQuIL
interactive) is a ``Learner``::

    learner = moma.AdVIL("Pendulum-v1", demos=demos, config=moma.AdVIL.Config(steps=5_000), seed=0)
    learner.learn(5_000)              # n of its steps; call again to continue
    moma.evaluate(learner.policy, "Pendulum-v1")
    learner.save("advil.zip")          # everything needed to continue exactly
    learner = moma.AdVIL.load("advil.zip")

A learner's steps are its ``unit``: gradient updates (offline), environment steps (online) or
rounds (interactive). While it learns it calls its callbacks at *points*, the places where its
state can be saved and resumed exactly: the end of a chunk of ``log_every`` updates (offline),
the start of an SB3 rollout (online), the end of a round (interactive). ``moma.training.train``
builds evaluation, checkpoints, metrics and progress from these callbacks, the same way for all:
the points are the only way a learner's metrics go out, so ``learn(n, callbacks=[...])`` sees the
rows a ``moma.train`` run writes (``moma.training.writers`` has callbacks that write them).

A learner's randomness is its own: building it seeds Python's, numpy's and torch's global
generators from its ``seed`` as a run of that seed alone would, and the state they are left in is
kept by the learner and swapped in around everything it does (``learn``, ``save``, ``state_dict``,
``load_state_dict``, the driver's hooks), the caller's state being restored after. Building another
learner, or drawing from the global generators, between construction and ``learn`` changes nothing.
"""

from __future__ import annotations

import dataclasses
import io
import json
import functools
import inspect
import os
import random
import tempfile
import zipfile
from abc import ABC, ABCMeta, abstractmethod
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ClassVar, Iterable, Sequence, TypeVar

from moma.errors import ConfigError, DataError

L = TypeVar("L", bound="Learner")

#: The saved learner's format (``Learner.save``): a zip of learner.json, state.pt, policy.zip, demos.npz.
LEARNER_FORMAT = "moma-learner"
LEARNER_FORMAT_VERSION = 1


class Callback:
    """Hooks a learner calls while it learns; override what you need.

    ``on_point(learner, step, metrics)``: at every point (see the module docstring). ``step`` is
    the x of a learning curve there (updates, environment steps or the round just finished);
    ``metrics`` are the learner's means since the last point (may be empty). Return True to stop.
    The points are the only way a learner's metrics go out: ``moma.training.writers`` has callbacks
    that write them (JSON lines and CSV, TensorBoard, Weights & Biases).
    """

    def on_start(self, learner: "Learner") -> None:
        pass

    def on_point(self, learner: "Learner", step: int, metrics: dict[str, float]) -> bool | None:
        return None

    def on_end(self, learner: "Learner") -> None:
        pass


class CallbackList(Callback):
    def __init__(self, callbacks: Iterable[Callback] = ()):
        self.callbacks = list(callbacks)
        for c in self.callbacks:
            if not isinstance(c, Callback):
                raise ConfigError(f"callbacks must be moma.training.Callback instances, got {type(c).__name__}")

    def on_start(self, learner):
        for c in self.callbacks:
            c.on_start(learner)

    def on_point(self, learner, step, metrics):
        stop = False
        for c in self.callbacks:
            stop = bool(c.on_point(learner, step, metrics)) or stop
        return stop

    def on_end(self, learner):
        for c in self.callbacks:
            c.on_end(learner)


def env_id_of(env: Any) -> str:
    """``env`` (an id, a Gymnasium env or a factory) as a ``moma.envs.EnvSource``: a str, its id."""
    from moma.envs import as_env_source

    return as_env_source(env)


def global_random_state() -> tuple[Any, Any, Any]:
    """Python's, numpy's (legacy) and torch's (CPU) global generator states."""
    import numpy as np
    import torch

    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def set_global_random_state(state: tuple[Any, Any, Any]) -> None:
    import numpy as np
    import torch

    random.setstate(state[0])
    np.random.set_state(state[1])
    torch.set_rng_state(state[2])


class _OwnRandomness(ABCMeta):
    """Builds a learner on the global generators, then keeps their state as the learner's own
    and gives the caller's back (the subclass's construction included, which ``__init__`` alone
    could not wrap)."""

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        caller = global_random_state()
        try:
            learner = super().__call__(*args, **kwargs)
            learner._random_state = global_random_state()
            learner._random_depth = 0
        finally:
            set_global_random_state(caller)
        return learner

    @property
    def __signature__(cls) -> inspect.Signature:
        """``__init__``'s, so that ``help`` and ``inspect.signature`` show the learner's arguments, not ``__call__``'s."""
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        return inspect.Signature(params)


#: What runs on the learner's own generator state (each subclass's definitions are wrapped).
_OWN_RANDOMNESS = ("_learn", "state_dict", "load_state_dict", "prepare_checkpoint", "after_checkpoint", "after_resume",
                   "on_evaluated")


def _on_own_randomness(method):
    @functools.wraps(method)
    def wrapped(self, *args, **kwargs):
        with self.own_randomness():
            return method(self, *args, **kwargs)

    wrapped._own_randomness = True
    return wrapped


class Learner(ABC, metaclass=_OwnRandomness):
    """An imitation learner: build it, ``learn(n)``, read ``policy``, ``save`` and ``load``.

    Subclasses set ``name`` (the CLI's), ``Config`` (a frozen dataclass of the paper's defaults),
    ``unit`` and ``needs`` (``"demos"``, ``"expert"``), and implement ``_learn``,
    ``policy``, ``state_dict`` and ``load_state_dict``.
    """

    name: ClassVar[str]
    Config: ClassVar[type]
    unit: ClassVar[str]  # "updates", "env steps" or "rounds"
    needs: ClassVar[tuple[str, ...]] = ()
    #: env id -> config overrides (the paper's per-environment tables); ``config_for`` applies them
    presets: ClassVar[dict[str, dict[str, Any]]] = {}
    #: the device types its updates can run on (``device="auto"`` takes CUDA only where listed)
    device_types: ClassVar[tuple[str, ...]] = ("cpu", "cuda")

    def __init__(self, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None, seed: int = 0,
                 device: Any = "cpu"):
        from moma.nets import resolve_device
        from moma.seeding import seed_everything

        self.env_id = env_id_of(env)  # a moma.envs.EnvSource: the str id, and how to make the env
        self.device = resolve_device(device, type(self).name, self.device_types)
        if config is None:
            config = self.config_for(self.env_id)
        if not isinstance(config, self.Config):
            raise ConfigError(f"{self.name}: config must be a {self.Config.__module__}.Config, got {type(config).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{self.name}: seed must be a non-negative integer, got {seed!r}")
        if "demos" in self.needs and demos is None:
            raise ConfigError(f"{self.name} learns from demonstrations: give demos= (a moma.data.Dataset or a file)")
        if "expert" in self.needs and expert is None and not getattr(config, "expert", None):
            raise ConfigError(f"{self.name} asks an expert: give expert=")
        self.config, self.seed = config, int(seed)
        self.demos = _as_dataset(demos, self.env_id) if demos is not None else None
        self.expert = expert
        self.stopped = False  # True once the learner has decided to stop (AdVIL's collapse detector)
        seed_everything(self.seed)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for name in _OWN_RANDOMNESS:
            method = cls.__dict__.get(name)
            if callable(method) and not getattr(method, "_own_randomness", False):
                setattr(cls, name, _on_own_randomness(method))

    @contextmanager
    def own_randomness(self):
        """Run the block on this learner's global generator state (see the module docstring),
        giving the caller's back after; nested blocks run straight through."""
        own = self.__dict__.get("_random_state")
        if own is None or self._random_depth:  # being built, or already inside
            yield
            return
        caller = global_random_state()
        set_global_random_state(own)
        self._random_depth += 1
        try:
            yield
        finally:
            self._random_depth -= 1
            self._random_state = global_random_state()
            set_global_random_state(caller)

    # -- configuration ----------------------------------------------------------------------------
    @classmethod
    def config_for(cls, env: Any, **overrides: Any) -> Any:
        """The paper's config for ``env`` (its preset applied), then ``overrides`` (type-checked)."""
        from moma.config import replace_checked

        cfg = replace_checked(cls.Config(), cls.presets.get(env_id_of(env), {}), where=f"{cls.name} preset")
        return replace_checked(cfg, overrides, where=cls.name)

    # -- learning -----------------------------------------------------------------------------------
    @property
    @abstractmethod
    def step(self) -> int:
        """Steps (of ``unit``) done so far."""

    def learn(self: L, n: int, callbacks: Sequence[Callback] | Callback = (), progress: bool = False) -> L:
        """Train for ``n`` more steps (updates, environment steps or rounds: ``unit``). Returns self.

        ``n`` decides how long, as in SB3's ``learn``; the config's length (``steps``; ``rounds`` for the
        interactive learners) is the planned run, which ``moma.train`` runs by default and which a
        schedule that needs a horizon reads. Each learner's docstring says how its steps are
        counted. A callback returning True at a point, or the learner deciding to stop, ends it early."""
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ConfigError(f"{self.name}.learn: n must be a non-negative integer, got {n!r}")
        cbs = callbacks if isinstance(callbacks, CallbackList) else CallbackList([callbacks] if isinstance(callbacks, Callback) else callbacks)
        with self.own_randomness():
            cbs.on_start(self)
            try:
                if n and not self.stopped:
                    self._learn(n, cbs, progress)
            finally:
                cbs.on_end(self)
        return self

    @abstractmethod
    def _learn(self, n: int, callbacks: CallbackList, progress: bool) -> None: ...

    @property
    @abstractmethod
    def policy(self) -> Any:
        """The current policy: a ``moma.policies.MomaPolicy`` (``predict`` as SB3's, ``act`` as moma's)."""

    @abstractmethod
    def schedule(self) -> Any:
        """The ``moma.training.Schedule`` its config asks for (length, evaluations, checkpoints)."""

    def evaluation_policy(self) -> Any:
        """What ``moma.training.train`` evaluates (the policy; online: the SB3 model it is made from)."""
        return self.policy

    def on_evaluated(self, point: dict) -> None:
        """Called after each evaluation of ``moma.training.train`` with its point."""

    def nominal_checkpoints(self) -> bool:
        """True when checkpoints must fall on evaluations (online: both at rollout starts)."""
        return False

    def final_metrics(self) -> dict[str, float]:
        """Numbers for a run's final.json besides its evaluations (the last metrics, by default)."""
        return {}

    def prepare_checkpoint(self) -> None:
        """Called just before a checkpoint is taken (online learners reset their envs here)."""

    def after_checkpoint(self) -> None:
        """Called just after a checkpoint was taken (online learners reset their envs here)."""

    def after_resume(self) -> None:
        """Called after ``load_state_dict`` when a run resumes from a checkpoint."""

    # -- state --------------------------------------------------------------------------------------
    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: tensors, numpy arrays and plain data."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def save(self, path: str | os.PathLike) -> Path:
        """Write the learner to one zip (atomically): ``learner.json`` (what it is), ``state.pt``
        (``weights_only``-loadable state), ``policy.zip`` (``moma.policies.load_policy``) and, for
        learners built from demonstrations, ``demos.npz`` (moma's format)."""
        with self.own_randomness():
            return self._save(Path(path))

    def _save(self, path: Path) -> Path:
        from moma.io import atomic_write_bytes
        from moma.training.state import state_bytes

        meta = {
            "format": LEARNER_FORMAT, "format_version": LEARNER_FORMAT_VERSION,
            "learner": f"{type(self).__module__}:{type(self).__qualname__}", "name": self.name,
            "env_id": str(self.env_id), "env": self.env_id.record(), "seed": self.seed, "step": self.step, "unit": self.unit,
            "config": config_to_json(self.config),
            # an expert object cannot be saved: load() then needs it again
            "expert": None if self.expert is None else (self.expert if isinstance(self.expert, str) else repr(self.expert)),
            "expert_object": self.expert is not None and not isinstance(self.expert, str),
        }
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("learner.json", json.dumps(meta, indent=1))
            zf.writestr("state.pt", state_bytes(self.state_dict()))
            with tempfile.TemporaryDirectory() as tmp:
                zf.writestr("policy.zip", self.policy.save(Path(tmp) / "policy.zip").read_bytes())
                if self.demos is not None:
                    from moma.data import save_demos

                    zf.writestr("demos.npz", save_demos(self.demos, Path(tmp) / "demos.npz").read_bytes())
        atomic_write_bytes(path, buffer.getvalue())
        return path

    @classmethod
    def load(cls: type[L], path: str | os.PathLike, *, expert: Any = None, demos: Any = None, env: Any = None,
             device: Any = "cpu") -> L:
        """A learner saved by ``save``, ready to continue. Interactive learners whose expert is not
        named by their config (an object given as ``expert=``) need it given again, and so does a
        learner built on a ``gymnasium.Env`` instance or a factory its ``env=`` (never rebuilt
        from the id alone). ``device``: where it continues (the file does not depend on it).
        The class the file names must be registered (``moma.register_learner``, or the
        ``moma.learners`` entry points): moma never imports a path because a file names it."""
        from moma.training.state import load_state_bytes

        path = Path(path)
        meta, state, saved_demos = read_learner_file(path, with_demos=demos is None)
        target = resolve_learner_class(meta["learner"], path)
        if cls is not Learner and not issubclass(target, cls):
            raise DataError(f"{path}: holds a {meta['name']} learner, not {cls.name}; load it with {target.__name__}.load")
        from moma.config import config_from_json

        config = config_from_json(target.Config, meta["config"], where=f"{path}: config")
        if expert is None and meta.get("expert_object"):
            raise ConfigError(f"{path}: this {meta['name']} learner was built with an expert object ({meta['expert']}); "
                              "give it again: load(path, expert=...)")
        if expert is None and isinstance(meta.get("expert"), str) and not meta.get("expert_object"):
            expert = meta["expert"]
        learner = target(_saved_env(meta, env, path), demos=demos if demos is not None else saved_demos, expert=expert,
                         config=config, seed=int(meta["seed"]), device=device)
        try:
            learner.load_state_dict(load_state_bytes(state, f"{path}: state.pt"))
        except (KeyError, IndexError, TypeError, ValueError, AttributeError, RuntimeError) as err:
            if isinstance(err, DataError):
                raise
            reason = str(err).splitlines()[0] if str(err) else ""
            raise DataError(f"{path}: state.pt does not fit a {meta['name']} learner of this config "
                            f"({type(err).__name__}: {reason[:200]}); save the learner again") from None
        return learner

    def __repr__(self) -> str:
        return f"{type(self).__name__}(env={self.env_id!r}, seed={self.seed}, step={self.step} {self.unit})"


def _saved_env(meta: dict, env: Any, path: Path) -> Any:
    """The env to rebuild a saved learner on: ``env`` when given, else its recorded id and kwargs."""
    record = meta.get("env") if isinstance(meta.get("env"), dict) else {"id": meta["env_id"], "kind": "id", "kwargs": {}}
    if env is not None:
        return env
    if record.get("kind") != "id" or not isinstance(record.get("kwargs"), dict):
        what = {"instance": "a gymnasium.Env instance", "factory": "a factory"}.get(record.get("kind"), "kwargs JSON cannot hold")
        raise ConfigError(f"{path}: this {meta['name']} learner was built on {what} ({meta['env_id']}), which the file "
                          "cannot hold; give the environment again: load(path, env=...)")
    from moma.envs import as_env_source

    return as_env_source(meta["env_id"], **record["kwargs"])


#: learner.json holds names, numbers and a config: far less than this.
LEARNER_JSON_LIMIT = 16 << 20


def read_learner_file(path: Path, with_demos: bool = True) -> tuple[dict, bytes, Any]:
    """(learner.json, state.pt's bytes, the Dataset or None) of a saved learner, checked.

    Every member is read within one ``moma.files.ReadBudget`` for the file (learner.json within
    ``LEARNER_JSON_LIMIT``), the embedded demonstrations' arrays included; ``with_demos=False``
    leaves them unread (None)."""
    from moma.files import ReadBudget, check_zip_bytes, open_regular, open_zip, read_member

    expected = "a learner saved by Learner.save"
    budget = ReadBudget(path)
    with open_regular(path, "saved learner", expected) as handle, open_zip(handle, path, f"a saved moma learner ({expected})") as zf:
        names = set(zf.namelist())
        missing = {"learner.json", "state.pt"} - names
        if missing:
            raise DataError(f"{path}: not a saved moma learner (no {', '.join(sorted(missing))} inside)")
        raw = read_member(zf, path, "learner.json", limit=LEARNER_JSON_LIMIT, budget=budget)
        try:
            meta = json.loads(raw)
        except (ValueError, RecursionError) as err:
            raise DataError(f"{path}: learner.json is not valid JSON ({str(err)[:80]})") from None
        _check_learner_json(meta, path)
        state = read_member(zf, path, "state.pt", budget=budget)
        check_zip_bytes(state, f"{path}: state.pt", budget)
        demos_bytes = read_member(zf, path, "demos.npz", budget=budget) if with_demos and "demos.npz" in names else None
    demos = None
    if demos_bytes is not None:
        from moma.data.formats import read_demos

        demos = read_demos(io.BytesIO(demos_bytes), f"{path}: demos.npz", budget=budget,
                           paper_refusal="a saved learner's demonstrations are in moma's format (Learner.save writes them so); "
                                         "give the demonstrations again: load(path, demos=FILE)")
    return meta, state, demos


def _check_learner_json(meta: Any, path: Path) -> None:
    if not isinstance(meta, dict) or meta.get("format") != LEARNER_FORMAT:
        raise DataError(f"{path}: learner.json: expected format {LEARNER_FORMAT!r}")
    if meta.get("format_version") != LEARNER_FORMAT_VERSION:
        raise DataError(f"{path}: learner.json: format_version {meta.get('format_version')!r}, this moma reads {LEARNER_FORMAT_VERSION}")
    for key, kind in (("learner", str), ("env_id", str), ("seed", int), ("config", dict), ("name", str)):
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise DataError(f"{path}: learner.json: field {key!r} must be a {kind.__name__}, got {str(meta.get(key))[:80]!r}")


def resolve_learner_class(target: str, path: Path) -> type[Learner]:
    """The class a saved learner names (``"module:Class"``), if it is registered
    (``moma.learners``: the built-ins, those registered in the process and those installed
    through entry points): an allowlist, so a file never makes moma import what it names."""
    from moma.learners import registered_class

    cls = registered_class(target)
    if cls is None:
        raise DataError(f"{path}: learner.json names {target!r}, not one of the registered learners "
                        "(moma.register_learner, or the moma.learners entry points)")
    return cls


def config_to_json(config: Any) -> dict[str, Any]:
    from moma.io import as_json

    return as_json(dataclasses.asdict(config))


def _as_dataset(demos: Any, env_id: str):
    from moma.data import Dataset, load_demos

    if isinstance(demos, Dataset):
        return demos
    if isinstance(demos, (str, os.PathLike)):
        return load_demos(demos, env_id=env_id)
    raise ConfigError(f"demos: expected a moma.data.Dataset or the path of a demonstrations file, got {type(demos).__name__}")
