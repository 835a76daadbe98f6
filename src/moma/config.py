"""Config dataclasses: one way to declare a field, one way to change one, checked by type.

Every algorithm's ``Config`` is a frozen dataclass whose fields are declared with ``field(default,
help)``; the help (naming the paper's table) becomes the option's help of ``moma train NAME``.
``replace_checked`` is the one place a config is changed from outside (presets, a run's
overrides, the CLI, a saved learner): unknown fields, wrong types and values that the field's type
cannot hold are refused with a one-line ``ConfigError`` naming the field; ranges are checked by
each Config's ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Mapping

from moma.errors import ConfigError


def field(default: Any, help: str, **metadata: Any) -> Any:
    """A Config field with its default and its help (shown by ``moma train NAME --help``)."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("use tuples for sequence defaults")
    return dataclasses.field(default=default, metadata={"help": help, **metadata})


def field_help(f: dataclasses.Field) -> str:
    return str(f.metadata.get("help", ""))


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def coerce(value: Any, hint: Any, name: str) -> Any:
    """``value`` as the type ``hint`` declares (int, float, bool, str, tuple[int, ...], X | None,
    Literal[...]), or a ConfigError naming ``name``. JSON lists become tuples; an int is a float."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return coerce(value, arg, name)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{name}: expected {_describe(hint)}, got {value!r}")
    if origin is typing.Literal:
        if value in args:
            return value
        raise ConfigError(f"{name}: expected one of {', '.join(map(repr, args))}, got {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name}: expected a list of {_describe(args[0])}, got {value!r}")
        inner = args[0] if args else Any
        return tuple(coerce(v, inner, f"{name}[{i}]") for i, v in enumerate(value))
    if hint is Any:
        return value
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{name}: expected true or false, got {value!r}")
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
            return int(value)
        raise ConfigError(f"{name}: expected an integer, got {value!r}")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
            if math.isnan(value):
                raise ConfigError(f"{name}: expected a number, got NaN")
            return value
        raise ConfigError(f"{name}: expected a number, got {value!r}")
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{name}: expected a string, got {value!r}")
    return value


def _describe(hint: Any) -> str:
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(hint, str(hint))


def replace_checked(config: Any, overrides: Mapping[str, Any] | None, where: str = "config") -> Any:
    """``dataclasses.replace(config, **overrides)`` with every value type-checked (see ``coerce``)."""
    if not overrides:
        return config
    cls = type(config)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"{where}: {cls.__module__.rsplit('.', 1)[-1]}'s Config has no field {', '.join(unknown)}")
    hints = _hints(cls)
    values = {k: coerce(v, hints[k], k) for k, v in overrides.items()}
    return dataclasses.replace(config, **values)


def config_from_json(cls: type, values: Mapping[str, Any], where: str = "config") -> Any:
    """A ``cls`` from a saved config (JSON): fields it lacks take their defaults."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where}: expected an object of config fields, got {type(values).__name__}")
    return replace_checked(cls(), dict(values), where=where)


def require(config: Any, name: str, ok: bool, field_name: str, expected: str) -> None:
    """A range check of a Config's ``__post_init__``: a ConfigError naming the learner, the field,
    what was expected and what it got, unless ``ok``."""
    if not ok:
        raise ConfigError(f"{name}: {field_name} must be {expected}, got {getattr(config, field_name)!r}")


def differences(config: Any, base: Any | None = None) -> dict[str, Any]:
    """The fields where ``config`` differs from ``base`` (default: its class's defaults)."""
    base = type(config)() if base is None else base
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if getattr(config, f.name) != getattr(base, f.name)}
