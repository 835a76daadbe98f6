"""``moma train NAME``: one subcommand per algorithm, its options generated from the algorithm's Config.

Every field of the Config is a typed option with the field's help (which names the paper's
table) and its choices; values are parsed, then checked once by the Config itself, as from Python
(``moma.config``: types, choices, finite numbers, then the Config's ranges), before anything runs.
``--n-trajectories K`` takes the first K trajectories of ``--demos`` (a file or
``minari:<dataset id>``). An option that does not exist gets "did you mean" (``moma.cli``). A run
goes into a store (``--out``, default
``runs/train``) as one run of the experiment runner: ``status.json`` says where it is, rerunning
the same command resumes it from its last checkpoint (after Ctrl-C, SIGTERM or a crash), a
complete run is not trained again, and ``--overwrite`` starts it over.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import importlib.util
import sys
import types
import typing
from pathlib import Path
from typing import Any

from moma.errors import ConfigError

#: Options of ``moma train NAME`` that are not Config fields (a Config field of the same name is
#: set through them: ``--n-trajectories`` sets the run's, and the online Configs' default).
RUN_OPTIONS = ("n_trajectories",)

NONE_WORDS = ("none", "null")


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _scalar(kind: type, optional: bool, minimum: int | None = None):
    def parse(text: str):
        if optional and text.lower() in NONE_WORDS:
            return None
        try:
            value = _parse_bool(text) if kind is bool else kind(text)
        except ValueError:
            expected = {int: "an integer", float: "a number"}.get(kind, kind.__name__)
            raise argparse.ArgumentTypeError(f"expected {expected}{' or none' if optional else ''}, got {text!r}") from None
        if minimum is not None and value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its error
    return parse


def _sequence(kind: type):
    """One or more values, space- or comma-separated (``--hidden 64 64`` or ``--hidden 64,64``)."""
    one = _scalar(kind, False)

    def parse(text: str):
        return tuple(one(part) for part in text.split(",") if part)

    parse.__name__ = kind.__name__
    return parse


def add_config_options(parser: argparse.ArgumentParser, config_cls: type, skip: tuple[str, ...] = ()) -> list[str]:
    """One ``--field-name`` option per field of ``config_cls``, typed from its annotation, with
    the field's help, default and choices. Returns the field names added (their defaults are None:
    given or not). Values are checked by the Config itself (``moma.config.check_value``)."""
    from moma.config import field_choices

    hints = typing.get_type_hints(config_cls)
    names = []
    for f in dataclasses.fields(config_cls):
        if f.name in skip:
            continue
        hint = hints[f.name]
        choices = field_choices(f, hint)
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        optional = origin in (typing.Union, types.UnionType) and type(None) in args
        if optional:
            hint = next(a for a in args if a is not type(None))
            origin, args = typing.get_origin(hint), typing.get_args(hint)
        default = f.default if f.default is not dataclasses.MISSING else None
        text = f.metadata.get("help", "") or f.name.replace("_", " ")
        shown = f"; one of: {', '.join(map(str, choices))}" if choices else ""
        help_text = f"{text} (default: {_show(default)}{shown})".replace("%", "%%")
        flag = "--" + f.name.replace("_", "-")
        if origin is tuple:
            parser.add_argument(flag, dest=f.name, type=_sequence(args[0]), nargs="+", default=None, metavar="N", help=help_text)
        elif typing.get_origin(hint) is typing.Literal or hint in (int, float, bool, str):
            kind = str if typing.get_origin(hint) is typing.Literal else hint
            metavar = {int: "INT", float: "FLOAT", bool: "BOOL", str: "TEXT"}[kind] + ("|none" if optional else "")
            if choices:
                metavar = "{" + ",".join(map(str, choices)) + "}" + ("|none" if optional else "")
            parser.add_argument(flag, dest=f.name, type=_scalar(kind, optional), default=None, metavar=metavar, help=help_text)
        else:  # pragma: no cover - a Config field of a type this CLI cannot parse
            raise TypeError(f"{config_cls.__qualname__}.{f.name}: no CLI option for type {hint}")
        names.append(f.name)
    return names


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(map(str, value))
    return "none" if value is None else str(value)


def register(sub) -> None:
    """``moma train NAME`` for every learner of the registry (``moma.learners``): the built-ins,
    those registered in this process and those installed through the ``moma.learners`` entry
    points. Each one's options (and its module) load only when its command is parsed."""
    from moma.learners import learner_names

    p = sub.add_parser("train", help="train one of the paper's imitation learners",
                       description="Train an imitation learner; each algorithm lists its Config's fields as options.")
    s = p.add_subparsers(dest="algorithm", metavar="ALGORITHM", required=True)
    for name in learner_names():
        doc = _learner_doc(name) or name
        q = s.add_parser(name, help=doc.split("\n")[0], description=doc.split("\n\n")[0],
                         formatter_class=argparse.RawDescriptionHelpFormatter)
        q.vocabulary_owner = name  # "did you mean" reads this learner's replaced names (moma.cli)
        if hasattr(q, "lazy"):  # moma's parser: the options (and the learner's module) load when parsed
            q.lazy = functools.partial(add_learner_options, q, name)
        else:
            add_learner_options(q, name)


def _learner_doc(name: str) -> str:
    """What ``moma train --help`` says of learner ``name``: its module's docstring, read without
    importing it (a class registered in the process: the class's docstring)."""
    from moma.learners import BUILTIN, _entry

    entry = BUILTIN.get(name) or _entry(name)
    if not isinstance(entry, str):
        return (entry.__doc__ or "").strip()
    try:
        return _module_doc(entry.partition(":")[0])
    except Exception:  # an installed package whose source cannot be read: its name will do
        return ""


def _module_doc(module: str) -> str:
    """A module's docstring, read from its source: ``moma train --help`` imports no learner."""
    if module in sys.modules:
        return (sys.modules[module].__doc__ or "").strip()
    spec = importlib.util.find_spec(module)
    return (ast.get_docstring(ast.parse(Path(spec.origin).read_text(encoding="utf-8"))) or "").strip()


def add_learner_options(q: argparse.ArgumentParser, name: str) -> None:
    """The options of ``moma train NAME``: the run's, then one per field of the learner's Config."""
    from moma.algorithms import get_learner

    cls = get_learner(name)
    q.add_argument("--env", required=True, help="environment id, e.g. HalfCheetahBulletEnv-v0 (moma envs lists them)")
    if "demos" in cls.needs:
        q.add_argument("--demos", required=True, type=str, metavar="FILE",
                       help="demonstrations: moma's .npz, the paper's with --trusted, or minari:<dataset id>")
        q.add_argument("--trusted", action="store_true", help="allow pickle-based demo files (the paper's); only for files you trust")
        field = next((f for f in dataclasses.fields(cls.Config) if f.name == "n_trajectories"), None)
        default = field.default if field is not None else None
        q.add_argument("--n-trajectories", type=_scalar(int, False, minimum=1), default=None, metavar="K",
                       help=f"use the first K trajectories (default: {default if default else 'all'})")
    q.add_argument("--seed", type=_scalar(int, False, minimum=0), default=0, metavar="INT", help="seed of all randomness (default 0)")
    q.add_argument("--out", type=Path, default=Path("runs") / "train", help="store folder; the run gets a folder of its own in it (default runs/train)")
    q.add_argument("--overwrite", action="store_true", help="start the run over when the store already holds it (default: resume or skip)")
    q.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"),
                   help="where the networks run: cpu (default), cuda, or auto (cuda when torch sees a GPU); not part of the run's id")
    fields = add_config_options(q.add_argument_group(f"{name} config ({cls.Config.__module__}.{cls.Config.__qualname__})"), cls.Config,
                                skip=RUN_OPTIONS)
    q.set_defaults(func=lambda args, cls=cls, fields=tuple(fields): run(args, cls, fields))


def run(args: argparse.Namespace, cls: type, fields: tuple[str, ...]) -> int:
    """Train ``cls`` (the learner class the parser was built from) as the parsed ``args`` say. The
    seed and ``--n-trajectories`` were range-checked by the parser; the config is checked here,
    once, before anything is written (the run's trainer rebuilds it from the spec's overrides)."""
    from moma.console import console
    from moma.experiments import RunSpec, Store
    from moma.experiments.runner import execute_job, make_job
    from moma.threads import configure_threads

    name = cls.name
    overrides = {}
    for f in fields:
        v = getattr(args, f)
        if v is not None:
            overrides[f] = [x for part in v for x in part] if isinstance(v, list) else v
    cls.config_for(args.env, **overrides)  # a bad value or range fails here, before any work
    from moma.nets import resolve_device

    resolve_device(args.device, name, getattr(cls, "device_types", ("cpu", "cuda")))  # cuda without CUDA: one line, before any work
    demos = getattr(args, "demos", None)
    if demos is not None and not demos.startswith("minari:"):
        from moma.files import open_regular

        demos = str(Path(demos))  # the spelling run ids have always used
        # before any run starts: moma.files says what is wrong with it
        open_regular(demos, "demonstrations file", "moma's .npz, the paper's with --trusted, or minari:<dataset id>").close()
    spec = RunSpec(name, args.env, seed=args.seed, data=demos, n_trajectories=getattr(args, "n_trajectories", None),
                   overrides=overrides, trusted=bool(getattr(args, "trusted", False)))
    store = Store(args.out)
    run_dir = store.run_dir(spec.run_id)
    threads = configure_threads()  # one by default; $MOMA_THREADS to change it (moma.threads)
    # --overwrite empties the folder only once the run's lock is held (refused while another process has it)
    outcome = execute_job(make_job(spec, store, num_threads=threads, capture=False, overwrite=args.overwrite,
                                   device=args.device))
    if outcome["state"] == "failed":
        raise ConfigError(f"{name} failed: {outcome['error']} (run folder {run_dir}, log {run_dir / 'log.txt'})")
    if outcome["state"] == "busy":
        raise ConfigError(f"{name}: run {spec.run_id}: {outcome['error']}")
    if outcome.get("skipped"):
        console.print(f"{name}: run {spec.run_id} is already complete in {run_dir} (--overwrite to train it again)")
        return 0
    _print_evals(run_dir, f"{name} on {args.env}, seed {args.seed}", cls.unit)
    metrics = outcome.get("metrics", {})
    shown = ", ".join(f"{k}={metrics[k]:.4g}" for k in ("final_return", "final_return_se", "best_return", "steps") if k in metrics)
    console.print(f"[bold green]{name} done[/]: {shown}")
    console.print(f"run folder {run_dir}: policy.zip (moma.load_policy), evals.jsonl, metrics.csv, TensorBoard events")
    return 0


def _print_evals(run_dir: Path, title: str, unit: str) -> None:
    """The run's learning curve: J at every evaluation."""
    from rich.table import Table

    from moma.console import console
    from moma.logging import read_jsonl

    path = run_dir / "evals.jsonl"
    if not path.exists():
        return
    table = Table(title=title)
    for col in (unit, "J mean", "std. error", "episodes"):
        table.add_column(col, justify="right")
    for p in read_jsonl(path):
        table.add_row(f"{p['step']:,}", f"{p['mean']:.1f}", f"{p['se']:.1f}", str(p["n"]))
    console.print(table)
