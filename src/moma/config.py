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
    """Run ``check_fields`` before ``cls``'s own ``__post_init__`` (once, at the outermost checking
    class: a subclass's ``super().__post_init__()`` does not check again)."""
    if cls.__dict__.get("_moma_checked"):
        return
    own = cls.__dict__.get("__post_init__")

    def __post_init__(self) -> None:
        outer = type(self).__post_init__
        if outer is __post_init__ or not getattr(outer, "_moma_checks", False):
            check_fields(self)
        if own is not None:
            own(self)
        else:
            for base in cls.__mro__[1:]:
                if "__post_init__" in base.__dict__:
                    base.__dict__["__post_init__"](self)
                    break

    __post_init__.__doc__ = getattr(own, "__doc__", None)
    __post_init__._moma_checks = True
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
        owner = owner_name(cls)
        hints = [f"{old} is now {new}" for old in unknown if (new := renamed(old, owner)) in names]
        raise ConfigError(f"{where}: {cls.__module__.rsplit('.', 1)[-1]}'s Config has no field {', '.join(unknown)}"
                          + (f" ({'; '.join(hints)})" if hints else ""))
    if getattr(cls, "_moma_checked", False):
        return dataclasses.replace(config, **overrides)  # it checks itself, with the learner's name
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {k: check_value(v, hints[k], k, choices=fields[k].metadata.get("choices"),
                             finite=fields[k].metadata.get("finite", True)) for k, v in overrides.items()}
    return dataclasses.replace(config, **values)


def config_from_json(cls: type, values: Mapping[str, Any], where: str = "config") -> Any:
    """A ``cls`` from a saved config (JSON): fields it lacks take their defaults; a field saved
    under a name ``VOCABULARY`` replaced is read under its new name (``saved_under_new_names``)."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where}: expected an object of config fields, got {type(values).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    return replace_checked(cls(), saved_under_new_names(values, names, owner_name(cls)), where=where)


def require(config: Any, name: str, ok: bool, field_name: str, expected: str) -> None:
    """A range check of a Config's ``__post_init__``: a ConfigError naming the learner, the field,
    what was expected and what it got, unless ``ok``."""
    if not ok:
        raise ConfigError(f"{name}: {field_name} must be {expected}, got {getattr(config, field_name)!r}")


def differences(config: Any, base: Any | None = None) -> dict[str, Any]:
    """The fields where ``config`` differs from ``base`` (default: its class's defaults)."""
    base = type(config)() if base is None else base
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if getattr(config, f.name) != getattr(base, f.name)}


# -- one vocabulary -------------------------------------------------------------------------------


class Term(NamedTuple):
    """One concept of the Configs: what it means, and the names it replaces (``"name"`` wherever
    it stands, ``"learner.name"`` in that learner's Config only). SB3's names are kept where a field
    goes straight to SB3 and no other family has the concept (``tau``, ``train_freq``, ...)."""

    meaning: str
    replaces: tuple[str, ...] = ()


#: The one name of every concept of the eight Configs (and of ``moma train``'s own options), and
#: the names it replaces. ``moma train`` answers a replaced name with "did you mean" the new one;
#: tests/test_vocabulary.py checks every Config against it.
VOCABULARY: dict[str, Term] = {
    # the run, its evaluations, checkpoints and logs (every family)
    "steps": Term("the run's length in the learner's unit: updates (offline) or environment steps (online); "
                  "what learn(n), moma.train(learner, steps) and moma train --steps count", ("total_timesteps",)),
    "rounds": Term("the run's length of an interactive learner, in rounds (its unit: moma.train's steps count rounds)"),
    "eval_every": Term("steps between evaluations (0: only at the end)", ("eval_freq",)),
    "eval_episodes": Term("episodes per evaluation"),
    "eval_seed": Term("seed of the first evaluation episode"),
    "checkpoint_every": Term("steps between checkpoints (0: never)"),
    "log_every": Term("updates between logged chunk means"),
    "progress": Term("draw a progress bar"),
    "n_trajectories": Term("expert trajectories used (the first K of the file)", ("n_trajs",)),
    # the policy and its optimisation
    "lr": Term("the policy's (the learner's) learning rate", ("learning_rate", "lr_pi")),
    "lr_schedule": Term("how the learning rate changes over the run"),
    "batch_size": Term("minibatch size of the learner's updates"),
    "hidden": Term("hidden sizes of the policy, continuous actions (every network, where one size serves all)"),
    "hidden_discrete": Term("hidden sizes for discrete actions", ("discrete_hidden",)),
    "activation": Term("hidden activation"),
    "init": Term("weight initialisation"),
    "squash": Term("continuous policy head: tanh into the bounds, or none"),
    "normalize_obs": Term("normalise states with the expert data"),
    "normalize_eps": Term("added to the expert std when normalising"),
    "gamma": Term("discount"),
    "max_grad_norm": Term("gradient-norm clipping (0: none)"),
    "clip_after": Term("clip only after this fraction of training"),
    "updates_per_round": Term("policy updates per round (interactive)", ("dagger.steps", "pi_steps")),
    "first_round_updates": Term("policy updates of round 0 when it is behavioural cloning", ("first_round_steps",)),
    # the supervised (BC) term
    "bc_loss": Term("the supervised loss on expert labels", ("loss",)),
    "bc_weight": Term("weight of the BC term", ("bc_scale",)),
    "entropy_weight": Term("weight of an entropy bonus in the policy's loss"),
    "l2_weight": Term("weight of an L2 penalty on the policy's weights"),
    "mse_weight": Term("weight of the policy's MSE towards the expert action"),
    "ortho_weight": Term("weight of the policy's orthogonal regulariser"),
    "ortho_gram": Term("which Gram matrix the orthogonal regulariser reads"),
    # the adversary f (discriminator, critic)
    "lr_f": Term("the adversary's (f's, the discriminator's) learning rate", ("f_lr", "disc_learning_rate")),
    "f_hidden": Term("hidden sizes of the adversary f", ("disc_hidden",)),
    "f_updates_per_round": Term("updates of the adversary f per round", ("f_steps", "disc_updates_per_round")),
    "f_update_every": Term("environment steps between updates of f (AdRIL's rounds)", ("f_update_freq",)),
    "f_obs": Term("which states f reads", ("discriminator_obs",)),
    "gp_weight": Term("weight of the adversary's gradient penalty"),
    "gp_target": Term("target norm of the adversary's gradient on interpolates", ("grad_target",)),
    "expert_batch_size": Term("expert pairs per batch of the adversary"),
    "lr_nu": Term("ValueDICE's nu learning rate (the release's name)"),
    "init_states": Term("ValueDICE's initial states"),
    # AdVIL's collapse detector
    "early_stop": Term("stop when the collapse detector fires"),
    "collapse_threshold": Term("collapse detector: robust sigmas of a spike"),
    "collapse_spikes": Term("collapse detector: spikes that make a collapse"),
    "collapse_window": Term("collapse detector: window, in logged points"),
    "collapse_warmup": Term("collapse detector: logged points ignored at the start"),
    # the online family: SB3's settings (SAC, DQN, PPO) and the replay buffer
    "restart_every": Term("environment steps between restarts of SB3's learn (none: one call)"),
    "sampling": Term("how batches mix expert and learner rows"),
    "expert_fraction": Term("share of expert rows in a balanced batch"),
    "buffer_size": Term("SB3's buffer_size: learner rows kept"),
    "learning_starts": Term("SB3's learning_starts: random-action steps before updates"),
    "tau": Term("SB3's tau: target network averaging"),
    "train_freq": Term("SB3's train_freq: environment steps between updates"),
    "gradient_steps": Term("SB3's gradient_steps: updates per train_freq"),
    "ent_coef": Term("SB3's ent_coef: entropy coefficient (SAC: 'auto' learns it)"),
    "temperature": Term("temperature of the Boltzmann policy of soft Q-learning"),
    "dqn_lr": Term("learning rate of the DQN (discrete actions)", ("dqn_learning_rate",)),
    "dqn_gamma": Term("discount of the DQN"),
    "dqn_batch_size": Term("minibatch of the DQN"),
    "dqn_train_freq": Term("SB3's DQN train_freq"),
    "dqn_target_update_interval": Term("SB3's DQN target_update_interval"),
    "dqn_learning_starts": Term("SB3's DQN learning_starts"),
    "n_steps": Term("SB3's PPO n_steps: steps per env copy per rollout"),
    "n_envs": Term("environment copies of the vector env"),
    "n_epochs": Term("SB3's PPO n_epochs"),
    "gae_lambda": Term("SB3's PPO gae_lambda"),
    # AdRIL
    "weighting": Term("AdRIL's weighting of past rounds"),
    "reward_scale": Term("factor on AdRIL's rewards"),
    "kernel": Term("AdRIL's kernel"),
    "bandwidth": Term("width of AdRIL's Gaussian kernel"),
    "n_centres": Term("rows per side of AdRIL's Gaussian kernel means"),
    # the interactive family
    "expert": Term("which expert answers"),
    "trajs_per_round": Term("trajectories rolled out per round"),
    "beta": Term("expert mixture of round i: beta**i"),
    "max_samples": Term("cap on the aggregated samples"),
    "warm_start": Term("keep training one policy across rounds"),
    "demo_labels": Term("labels of round 0's expert states"),
    "moments": Term("DAeQuIL's moments m(s, a)"),
    "forest_crash": Term("the forest's crash moment"),
    "forest_units": Term("units of the forest moments"),
    "round_weighting": Term("FTRL weights of the rounds"),
    "first_round": Term("what round 0 trains"),
}


def renamed(name: str, owner: str | None = None) -> str | None:
    """The name that replaces ``name`` (in learner ``owner``'s Config), or None if it is current."""
    for new, term in VOCABULARY.items():
        if name in term.replaces or (owner is not None and f"{owner}.{name}" in term.replaces):
            return new
    return None


def saved_under_new_names(values: Mapping[str, Any], names: Any, owner: str | None = None) -> dict[str, Any]:
    """``values`` (a config saved by an earlier moma) with each replaced name that is not one of
    ``names`` (the current fields) under the name that replaced it, when that one is a current
    field the saved config does not also hold. Saved files only: code and command lines that use a
    replaced name are refused, with the new name (``replace_checked``, ``moma train``)."""
    names = set(names)
    out = dict(values)
    for old in list(values):
        new = renamed(old, owner) if old not in names else None
        if new is not None and new in names and new not in values:
            out[new] = out.pop(old)
    return out


def refuse_renamed(**replaced: str):
    """A decorator: the function refuses each keyword of ``replaced`` (old name -> new name) with a
    one-line ``ConfigError`` naming the new one (moma renames rather than aliases before 1.0)."""

    def wrap(fn):
        @functools.wraps(fn)
        def call(*args, **kwargs):
            old = sorted(set(kwargs) & set(replaced))
            if old:
                raise ConfigError(f"{fn.__name__}: " + "; ".join(f"{o}= is now {replaced[o]}=" for o in old))
            return fn(*args, **kwargs)

        return call

    return wrap


def related_names(name: str, owner: str | None = None) -> list[str]:
    """Every name of ``name``'s concept (its one name and those it replaces), for "did you mean"."""
    new = renamed(name, owner) or (name if name in VOCABULARY else None)
    if new is None:
        return []
    return [new] + [old.rpartition(".")[2] for old in VOCABULARY[new].replaces
                    if "." not in old or owner is None or old.startswith(f"{owner}.")]
