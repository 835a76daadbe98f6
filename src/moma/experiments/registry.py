"""Trainers and figures, by name.

A trainer is registered as a ``"module:function"`` string and imported only when a run needs it,
in whichever process runs it (the sweep sends the string, not the function, to pool and Ray
workers, so a trainer registered at run time in the driver works there too). The paper's
algorithms all train through ``moma.experiments.trainers``. See ``moma.experiments`` for the
trainer contract.
"""

from __future__ import annotations

import importlib
from typing import Callable, Mapping, Sequence

from moma.errors import ConfigError, MomaError
from moma.experiments.spec import CURVE_AXES, SCALES, X_AXES, FigureSpec, RunSpec, Scale  # noqa: F401  (re-exported)

TrainerFn = Callable[..., Mapping[str, float]]


class TrainerNotAvailable(MomaError):
    """A figure needs a trainer whose module is not importable."""

# The trainers that are not learners. Every learner of the registry (``moma.learners``: the eight
# algorithms and any registered or installed) trains through one trainer, the public API beneath it.
_TRAINERS: dict[str, str] = {"toy": "moma.experiments.toy:train_run", "bounds": "moma.tabular.bounds:train_run"}
LEARNER_TRAINER = "moma.experiments.trainers:train_run"


def register_trainer(name: str, fn: str | TrainerFn) -> None:
    """Register ``fn(spec, ctx) -> dict`` under ``name`` (replacing any earlier one).

    Pass ``"package.module:function"``: it is imported lazily, by each worker. A function object
    is accepted when it can be found again by its module and qualified name (a top-level
    function), since worker processes import it; lambdas and closures are refused.
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"trainer name must be a non-empty string, got {name!r}")
    if callable(fn) and not isinstance(fn, str):
        target = f"{fn.__module__}:{fn.__qualname__}"
        try:
            same = resolve_target(target) is fn
        except Exception:
            same = False
        if not same:
            raise ConfigError(
                f"trainer {name!r}: {target} cannot be imported by a worker process; "
                "register a top-level function by its 'module:function' path"
            )
        fn = target
    if not isinstance(fn, str) or ":" not in fn:
        raise ConfigError(f"trainer {name!r}: expected 'module:function', got {fn!r}")
    _TRAINERS[name] = fn


def trainer_target(name: str) -> str:
    """The ``module:function`` string registered under ``name`` (a learner's: ``LEARNER_TRAINER``)."""
    from moma.learners import learner_names

    if name in _TRAINERS:
        return _TRAINERS[name]
    if name in learner_names():
        return LEARNER_TRAINER
    raise ConfigError(f"no trainer named {name!r}; known: {', '.join(trainer_names())}") from None


def trainer_names() -> list[str]:
    from moma.learners import learner_names

    return sorted({*_TRAINERS, *learner_names()})


def resolve_target(target: str) -> TrainerFn:
    """Import ``module:function`` (dotted attributes allowed after the colon)."""
    module_name, _, attr = target.partition(":")
    obj = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise ConfigError(f"{target} is not callable")
    return obj


def trainer_problem(name: str) -> str | None:
    """Why the trainer cannot be used yet ("not written yet", an import error), or None."""
    target = trainer_target(name)
    module_name = target.partition(":")[0]
    try:
        resolve_target(target)
    except ModuleNotFoundError as err:
        if err.name and (module_name == err.name or module_name.startswith(err.name + ".")):
            return "not written yet"
        return f"importing it fails: {type(err).__name__}: {err}"
    except AttributeError:
        return f"{module_name} has no {target.partition(':')[2]}"
    except Exception as err:  # a bug in the module itself: say so, do not call it missing
        return f"importing it fails: {type(err).__name__}: {err}"
    return None


def trainer_available(name: str) -> bool:
    """Whether the trainer's module imports and has the function (imports it)."""
    return trainer_problem(name) is None


def check_trainers(names: Sequence[str], what: str) -> None:
    """Raise ``TrainerNotAvailable`` naming the trainers that cannot be used, and why."""
    problems = {n: p for n in dict.fromkeys(names) if (p := trainer_problem(n))}
    if not problems:
        return
    if set(problems.values()) == {"not written yet"}:
        details = f" ({', '.join(trainer_target(n) for n in problems)}), not written yet"
    else:
        details = ": " + "; ".join(f"{n} ({trainer_target(n)}): {p}" for n, p in problems.items())
    plural = "s" if len(problems) > 1 else ""
    raise TrainerNotAvailable(f"{what} needs the trainer{plural} {', '.join(problems)}{details}")


# ---------------------------------------------------------------------------------------------
# Figures


_FIGURES: dict[str, FigureSpec] = {}


def register_figure(name: str, figure: FigureSpec) -> None:
    if name != figure.name:
        raise ConfigError(f"figure registered as {name!r} is named {figure.name!r}")
    _FIGURES[name] = figure


def get_figure(name: str) -> FigureSpec:
    _load_builtin_figures()
    try:
        return _FIGURES[name]
    except KeyError:
        raise ConfigError(f"no figure named {name!r}; known: {', '.join(figure_names())}") from None


def figure_names() -> list[str]:
    _load_builtin_figures()
    return list(_FIGURES)


def _load_builtin_figures() -> None:
    from moma.experiments.figures import BUILTIN

    for figure in BUILTIN:
        _FIGURES.setdefault(figure.name, figure)
