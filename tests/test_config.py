"""Configs check themselves from Python as from the CLI: one checker (moma.config), one message."""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
import pytest

from moma.algorithms import LEARNERS, get_learner
from moma.config import check_value, field, replace_checked
from moma.errors import ConfigError

NAMES = list(LEARNERS)


def config_classes():
    from moma.algorithms.interactive import InteractiveConfig

    classes = [get_learner(n).Config for n in NAMES] + [InteractiveConfig]
    try:
        from moma.algorithms.online import OffPolicyConfig
    except ImportError:  # pragma: no cover
        pass
    else:
        classes.append(OffPolicyConfig)
    return classes


def first_field(cls, kind):
    """The first field of ``cls`` declared ``kind`` (None if it has none)."""
    hints = typing.get_type_hints(cls)
    return next((f.name for f in dataclasses.fields(cls) if hints[f.name] is kind), None)


@pytest.mark.parametrize("cls", config_classes(), ids=lambda c: f"{c.__module__.rsplit('.', 1)[-1]}.{c.__name__}")
def test_every_config_checks_its_types_when_built(cls):
    cls()  # the defaults are of their types
    i, f, b = first_field(cls, int), first_field(cls, float), first_field(cls, bool)
    for bad, expected in [("100", "expected an integer, got '100'"), (100.5, "expected an integer, got 100.5"),
                          (True, "expected an integer, got True")]:
        with pytest.raises(ConfigError, match=f"{i}: {expected}"):
            cls(**{i: bad})
    for bad, expected in [(math.inf, "expected a finite number, got inf"), (-math.inf, "expected a finite number, got -inf"),
                          (math.nan, "expected a number, got NaN"), ("0.1", "expected a number, got '0.1'")]:
        with pytest.raises(ConfigError, match=f"{f}: {expected}"):
            cls(**{f: bad})
    if b is not None:
        for bad in ("no", "false", 0, 1):
            with pytest.raises(ConfigError, match=f"{b}: expected true or false"):
                cls(**{b: bad})


def test_values_are_normalised_as_their_types_say():
    BC = get_learner("bc")
    cfg = BC.Config(steps=1e3, lr=1, hidden=[32, np.int64(16)], normalize_obs=np.bool_(False), batch_size=np.int64(8))
    assert (cfg.steps, type(cfg.steps)) == (1000, int)
    assert (cfg.lr, type(cfg.lr)) == (1.0, float)
    assert cfg.hidden == (32, 16) and all(type(h) is int for h in cfg.hidden)
    assert cfg.normalize_obs is False and type(cfg.batch_size) is int
    assert BC.Config(steps=500) == BC.Config(steps=500.0)  # the same config, so the same run


def test_the_message_names_the_learner_and_the_field():
    with pytest.raises(ConfigError) as err:
        get_learner("bc").Config(steps="100")
    assert str(err.value) == "bc: steps: expected an integer, got '100'"
    with pytest.raises(ConfigError, match=r"^dagger: max_samples: expected an integer, got 2.5$"):
        get_learner("dagger").Config(max_samples=2.5)
    with pytest.raises(ConfigError, match=r"^bc: hidden\[1\]: expected an integer, got 'a'$"):
        get_learner("bc").Config(hidden=(64, "a"))
    with pytest.raises(ConfigError, match=r"^bc: hidden: expected a list of an integer, got 64$"):
        get_learner("bc").Config(hidden=64)


def test_optional_fields_take_none_or_their_type():
    AdRIL = get_learner("adril")
    assert AdRIL.Config(restart_every=None).restart_every is None
    assert AdRIL.Config(reward_scale=2).reward_scale == 2.0
    with pytest.raises(ConfigError, match="restart_every: expected an integer, got 'none'"):
        AdRIL.Config(restart_every="none")
    assert get_learner("daequil").Config(first_round_updates=None).first_round_updates is None


@pytest.mark.parametrize("name, field_name, choices", [
    ("bc", "bc_loss", ("mse", "gaussian")), ("advil", "squash", ("none", "tanh")), ("valuedice", "init_states", ("all", "first")),
    ("sqil", "sampling", ("standard", "balanced")), ("adril", "sampling", ("standard", "balanced")),
    ("adril", "kernel", ("indicator", "gaussian")), ("adril", "lr_schedule", ("linear", "constant")),
    ("dagger", "bc_loss", ("auto", "ce", "mse")), ("dagger", "activation", ("relu", "tanh", "elu")),
    ("daequil", "first_round", ("ftrl", "bc")), ("daequil", "demo_labels", ("actions", "headings")),
])
def test_string_choices_are_declared_once_and_checked(name, field_name, choices):
    cls = get_learner(name).Config
    f = next(f for f in dataclasses.fields(cls) if f.name == field_name)
    assert f.metadata["choices"] == choices  # sqil and adril redeclare sampling: its choices stay
    for value in choices:
        assert getattr(cls(**{field_name: value}), field_name) == value
    expected = ", ".join(choices[:-1]) + " or " + choices[-1]
    with pytest.raises(ConfigError, match=f"^{name}: {field_name} must be {expected}, got 'nonsense'$"):
        cls(**{field_name: "nonsense"})


def test_overrides_presets_and_saved_configs_go_through_the_same_checker():
    BC = get_learner("bc")
    with pytest.raises(ConfigError, match="^bc: lr: expected a finite number, got inf$"):
        BC.config_for("Pendulum-v1", lr=float("inf"))
    with pytest.raises(ConfigError, match="^bc: normalize_obs: expected true or false, got 'no'$"):
        replace_checked(BC.Config(), {"normalize_obs": "no"})
    with pytest.raises(ConfigError, match="has no field learning_rate"):
        replace_checked(BC.Config(), {"learning_rate": 1e-3})
    assert replace_checked(BC.Config(), {"hidden": [8, 8]}).hidden == (8, 8)  # JSON lists


def test_a_subclass_checks_once_and_keeps_its_own_post_init():
    calls = []

    @dataclasses.dataclass(frozen=True)
    class Base:
        x: int = field(1, "x")

        def __post_init__(self):
            calls.append("base")

    @dataclasses.dataclass(frozen=True)
    class Child(Base):
        y: float = field(0.5, "y", finite=False)

        def __post_init__(self):
            super().__post_init__()
            calls.append("child")

    @dataclasses.dataclass(frozen=True)
    class Plain(Child):  # no field of its own: Child's check still runs, before its ranges
        def __post_init__(self):
            calls.append("plain")
            super().__post_init__()

    with pytest.raises(ConfigError, match="x: expected an integer"):
        Plain(x=1.5)
    calls.clear()
    assert Child(y=math.inf).y == math.inf  # finite=False lets it be infinite
    assert calls == ["base", "child"]
    with pytest.raises(ConfigError, match="x: expected an integer"):
        Child(x="1")
    assert calls == ["base", "child"]  # the type check comes before the ranges


def test_check_value_by_hand():
    assert check_value(3, int | None, "n") == 3 and check_value(None, int | None, "n") is None
    assert check_value([1, 2], tuple[int, ...], "h") == (1, 2)
    assert check_value(2, float, "x") == 2.0
    with pytest.raises(ConfigError, match="must be a or b, got 'c'"):
        check_value("c", str, "s", choices=("a", "b"))
    with pytest.raises(ConfigError, match="expected an integer, got inf"):
        check_value(math.inf, int, "n")
