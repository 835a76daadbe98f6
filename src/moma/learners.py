"""The registry of learners: one list of every learner moma can build, train and load by name.

Everything that knows learners by name reads it: ``moma.algorithms.get_learner`` and
``LEARNERS``, the experiment runner's trainers, ``moma train NAME`` (its options generated from the
learner's Config) and ``Learner.load`` (which loads only a class registered here: an allowlist,
never an import path taken from the file).

A learner is registered under its ``name`` as a class, or as a ``"module:Class"`` string imported
when first used, so that listing the names imports nothing (``moma --help`` loads no learner)::

    moma.register_learner("advil-onesided", OneSidedAdVIL)     # or @moma.register_learner

    # in a package's pyproject.toml: `pip install` it and `moma train advil-onesided` works
    [project.entry-points."moma.learners"]
    advil-onesided = "my_variant:OneSidedAdVIL"

The eight built-in learners are registered the same way, as strings, when this module loads;
learners of other packages are found through the ``moma.learners`` entry-point group when a
name is first looked up. A name registered in a process is known in that process (``moma train``
runs its learner there); the worker processes of a sweep know the built-ins and entry points.
"""

from __future__ import annotations

import importlib
from typing import Any

from moma.errors import ConfigError

#: the entry-point group of learners outside moma (``[project.entry-points."moma.learners"]``)
ENTRY_POINT_GROUP = "moma.learners"

#: moma's own learners, in the order ``moma train --help`` lists them
BUILTIN: dict[str, str] = {
    "bc": "moma.algorithms.bc:BC",
    "valuedice": "moma.algorithms.valuedice:ValueDICE",
    "advil": "moma.algorithms.advil:AdVIL",
    "gail": "moma.algorithms.gail:GAIL",
    "sqil": "moma.algorithms.sqil:SQIL",
    "adril": "moma.algorithms.adril:AdRIL",
    "dagger": "moma.algorithms.dagger:DAgger",
    "daequil": "moma.algorithms.daequil:DAeQuIL",
}

_REGISTRY: dict[str, type | str] = {}  # name -> the class, or "module:Class" until first used
_entry_points_read = False


def register_learner(name: str, cls: type | str | None = None) -> Any:
    """Register learner class ``cls`` (a ``moma.training.Learner`` subclass whose ``name`` is
    ``name``, or its ``"module:Class"`` path, imported when first used) under ``name``, replacing
    any earlier one. Without ``cls`` it is a decorator: ``@register_learner("my-variant")``.
    Returns ``cls``."""
    if cls is None:
        return lambda c: register_learner(name, c)
    if not isinstance(name, str) or not name or name != name.strip() or any(c.isspace() for c in name):
        raise ConfigError(f"a learner's name must be a non-empty word, got {name!r}")
    if isinstance(cls, str):
        module, _, attr = cls.partition(":")
        if not module or not attr:
            raise ConfigError(f"learner {name!r}: expected a class or 'module:Class', got {cls!r}")
    else:
        _check_class(name, cls)
    _REGISTRY[name] = cls
    return cls


def unregister_learner(name: str) -> None:
    """Forget learner ``name`` (a test's variant, once it is done)."""
    _read_entry_points()
    _REGISTRY.pop(name, None)


def learner_names() -> list[str]:
    """Every registered name (the built-ins first), without importing any learner."""
    _read_entry_points()
    return list(_REGISTRY)


def learner_target(name: str) -> str:
    """``"module:Class"`` of learner ``name``, without importing it."""
    entry = _entry(name)
    return entry if isinstance(entry, str) else class_path(entry)


def get_learner(name: str) -> type:
    """The learner class registered under ``name`` (imported now when it was registered by path)."""
    entry = _entry(name)
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
        _check_class(name, obj)
        _REGISTRY[name] = entry = obj
    return entry


def registered_class(path: str) -> type | None:
    """The registered class whose ``"module:Class"`` is ``path`` (what ``Learner.save`` writes),
    or None: ``Learner.load``'s allowlist. Only the entry registered under that path is imported."""
    _read_entry_points()
    for name, entry in list(_REGISTRY.items()):
        if entry == path or (not isinstance(entry, str) and class_path(entry) == path):
            cls = get_learner(name)
            return cls if class_path(cls) == path else None
    # a package may register a class by a path it re-exports it under: its entries are imported
    package = path.partition(":")[0].partition(".")[0]
    for name, entry in list(_REGISTRY.items()):
        if isinstance(entry, str) and entry.partition(":")[0].partition(".")[0] == package and package != "moma":
            if class_path(cls := get_learner(name)) == path:
                return cls
    return None


def class_path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _entry(name: str) -> type | str:
    _read_entry_points()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ConfigError(f"no learner named {name!r}; known: {', '.join(_REGISTRY)}") from None


def _is_learner_class(cls: Any) -> bool:
    """A subclass of ``moma.training.Learner`` (read from its bases: the registry stands below the
    learner module, which reads it, and imports nothing of it)."""
    return isinstance(cls, type) and any(f"{base.__module__}.{base.__qualname__}" == "moma.training.learner.Learner"
                                         for base in cls.__mro__)


def _check_class(name: str, cls: Any) -> None:
    if not _is_learner_class(cls):
        raise ConfigError(f"learner {name!r}: {cls!r} is not a moma.training.Learner subclass")
    if getattr(cls, "name", None) != name:
        raise ConfigError(f"learner {name!r}: its class {cls.__qualname__} is named {getattr(cls, 'name', None)!r}; "
                          f"set {cls.__qualname__}.name = {name!r}")


def _read_entry_points() -> None:
    """Register the ``moma.learners`` entry points of the installed packages, once (by path: a
    package is imported only when its learner is used). A name registered in the process wins."""
    global _entry_points_read
    if _entry_points_read:
        return
    _entry_points_read = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        _REGISTRY.setdefault(ep.name, ep.value)


for _name, _target in BUILTIN.items():
    register_learner(_name, _target)
