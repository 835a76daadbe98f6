"""Config dataclasses: one way to declare a field, one way to change one, checked by type.

Every algorithm's ``Config`` is a frozen dataclass whose fields are declared with ``field(default,
help)``; the help (naming the paper's table) becomes the option's help of ``moma train NAME``. A
field may name its ``choices`` (listed in that help) and, for a float, ``finite=False`` when it may
be infinite.

A class with such a field checks itself when built, from Python as from the CLI: before its own
``__post_init__`` (the ranges) runs, every field is checked against its declared type by
``check_value``, the one checker the CLI, presets, run overrides and saved learners also go
through. No string for an int, no float with a fraction for an int, no string for a bool, only
finite numbers, tuples of the declared item type, ``None`` only where the type says ``X | None``,
one of the ``choices`` or of a ``Literal``. Values are normalised as the type says (an int for a
float field becomes a float, a list a tuple, 100.0 an int). A wrong value is a one-line
``ConfigError`` that names the learner and the field.

``replace_checked`` is the one place a config is changed from outside (presets, a run's
overrides, the CLI, a saved learner): unknown fields are refused there too.

``VOCABULARY`` is the one name of every concept the Configs share, and the names it replaces.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import sys
import types
import typing
from typing import Any, Mapping, NamedTuple

from moma.errors import ConfigError


def field(default: Any, help: str, *, choices: tuple | None = None, finite: bool = True, **metadata: Any) -> Any:
    """A Config field with its default and its help (shown by ``moma train NAME --help``).

    choices: the values a field may take (checked, and listed in the help); finite: False lets a
    float field be infinite (NaN never). The class it is declared in checks its types when built.
    """
    if isinstance(default, (list, dict, set)):
        raise TypeError("use tuples for sequence defaults")
    if choices is not None:
        choices = tuple(choices)
        metadata["choices"] = choices
    if not finite:
        metadata["finite"] = False
    f = dataclasses.field(default=default, metadata={"help": help, **metadata})
    f.__class__ = _CheckedField  # the same slots: only __set_name__ differs
    return f


class _CheckedField(dataclasses.Field):
    """A ``dataclasses.Field`` that, when its class is created, makes the class check its fields."""

    __slots__ = ()

    def __set_name__(self, owner: type, name: str) -> None:
        super().__set_name__(owner, name)
        if "choices" not in self.metadata:  # a field redeclared for its default keeps its choices
            for base in owner.__mro__[1:]:
                inherited = getattr(base, "__dataclass_fields__", {}).get(name)
                if inherited is not None:
                    if "choices" in inherited.metadata:
                        self.metadata = types.MappingProxyType({**self.metadata, "choices": inherited.metadata["choices"]})
                    break
        _check_when_built(owner)


def _check_when_built(cls: type) -> None:
    """Run ``check_fields`` before ``cls``'s own ``__post_init__`` (once, at the outermost class:
    a subclass's ``super().__post_init__()`` does not check again)."""
    if cls.__dict__.get("_moma_checked"):
        return
    own = cls.__dict__.get("__post_init__")

    def __post_init__(self) -> None:
        if type(self).__post_init__ is __post_init__:
            check_fields(self)
        if own is not None:
            own(self)
        else:
            for base in cls.__mro__[1:]:
                if "__post_init__" in base.__dict__:
                    base.__dict__["__post_init__"](self)
                    break

    __post_init__.__doc__ = getattr(own, "__doc__", None)
    cls.__post_init__ = __post_init__
    cls._moma_checked = True


def field_help(f: dataclasses.Field) -> str:
    return str(f.metadata.get("help", ""))


def field_choices(f: dataclasses.Field, hint: Any = None) -> tuple | None:
    """The values a field may take: its ``choices``, or its ``Literal`` type's, or None."""
    if "choices" in f.metadata:
        return tuple(f.metadata["choices"])
    inner = _strip_optional(hint)[0] if hint is not None else None
    if typing.get_origin(inner) is typing.Literal:
        return typing.get_args(inner)
    return None


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _strip_optional(hint: Any) -> tuple[Any, bool]:
    """(X, True) for ``X | None``, else (hint, False)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        rest = tuple(a for a in args if a is not type(None))
        return (rest[0] if len(rest) == 1 else typing.Union[rest]), True
    return hint, False


def owner_name(cls: type) -> str:
    """How errors name a Config's learner: its ``NAME``, or its module's, or the module."""
    module = sys.modules.get(cls.__module__)
    return str(getattr(cls, "NAME", None) or getattr(module, "NAME", None) or cls.__module__.rsplit(".", 1)[-1])


def check_fields(config: Any) -> None:
    """Check every field of the dataclass instance ``config`` against its declared type (and its
    choices), normalising values in place (see ``check_value``); a ConfigError naming the learner
    and the field otherwise. Config classes declared with ``field`` call it when built."""
    cls = type(config)
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        value = getattr(config, f.name)
        try:
            checked = check_value(value, hints[f.name], f.name, choices=f.metadata.get("choices"),
                                  finite=f.metadata.get("finite", True))
        except ConfigError as err:
            raise ConfigError(f"{owner_name(cls)}: {err}") from None
        if checked is not value:
            object.__setattr__(config, f.name, checked)


def check_value(value: Any, hint: Any, name: str, *, choices: tuple | None = None, finite: bool = True) -> Any:
    """``value`` as the type ``hint`` declares (int, float, bool, str, tuple[X, ...], X | None,
    Literal[...]) and among ``choices`` when given, or a ConfigError naming ``name``. JSON lists
    become tuples; an int or an integer-valued float is an int's; an int is a float's. Floats must
    be finite unless ``finite`` is False (NaN never)."""
    hint, optional = _strip_optional(hint)
    if value is None and optional:
        return None
    value = _coerce(value, hint, name, finite)
    if choices is not None and value not in choices:
        raise ConfigError(f"{name} must be {_or(choices)}, got {value!r}")
    return value


def coerce(value: Any, hint: Any, name: str) -> Any:
    """``check_value`` without choices (kept for callers that check a bare type)."""
    return check_value(value, hint, name)


def _coerce(value: Any, hint: Any, name: str, finite: bool) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        for arg in args:
            try:
                return _coerce(value, arg, name, finite)
            except ConfigError:
                pass
        raise ConfigError(f"{name}: expected {_describe(hint)}, got {value!r}")
    if origin is typing.Literal:
        if any(value == a and type(value) is type(a) for a in args):
            return value
        raise ConfigError(f"{name} must be {_or(args)}, got {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name}: expected a list of {_describe(args[0] if args else Any)}, got {value!r}")
        inner = args[0] if args else Any
        items = tuple(_coerce(v, inner, f"{name}[{i}]", finite) for i, v in enumerate(value))
        return value if isinstance(value, tuple) and all(a is b for a, b in zip(items, value)) else items
    if hint is Any:
        return value
    if hint is bool:
        if isinstance(value, bool):
            return value
        if type(value).__module__ == "numpy" and type(value).__name__ in ("bool_", "bool"):
            return bool(value)
        raise ConfigError(f"{name}: expected true or false, got {value!r}")
    if hint is int:
        if _is_bool(value):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, numbers.Integral):
            return int(value)
        if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer() and abs(value) < 2**53:
            return int(value)
        raise ConfigError(f"{name}: expected an integer, got {value!r}")
    if hint is float:
        if _is_bool(value) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        number = value if type(value) is float else float(value)
        if math.isnan(number):
            raise ConfigError(f"{name}: expected a number, got NaN")
        if finite and math.isinf(number):
            raise ConfigError(f"{name}: expected a finite number, got {number!r}")
        return number
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{name}: expected a string, got {value!r}")
    return value


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool) or (type(value).__module__ == "numpy" and type(value).__name__ in ("bool_", "bool"))


def _or(values: tuple) -> str:
    shown = [str(v) for v in values]
    return shown[0] if len(shown) == 1 else ", ".join(shown[:-1]) + " or " + shown[-1]


def _describe(hint: Any) -> str:
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(hint, str(hint))


def replace_checked(config: Any, overrides: Mapping[str, Any] | None, where: str = "config") -> Any:
    """``dataclasses.replace(config, **overrides)`` with every value type-checked (see ``check_value``)."""
    if not overrides:
        return config
    cls = type(config)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"{where}: {cls.__module__.rsplit('.', 1)[-1]}'s Config has no field {', '.join(unknown)}")
    if cls.__dict__.get("_moma_checked") or getattr(cls, "_moma_checked", False):
        return dataclasses.replace(config, **overrides)  # it checks itself, with the learner's name
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {k: check_value(v, hints[k], k, choices=fields[k].metadata.get("choices"),
                             finite=fields[k].metadata.get("finite", True)) for k, v in overrides.items()}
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
