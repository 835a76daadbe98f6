"""``moma train NAME``: one subcommand per algorithm, its options generated from the algorithm's Config.

Every field of the Config is a typed option with the field's help (which names the paper's
table); values are parsed and type-checked (``moma.config``) and range-checked (the Config's
``__post_init__``) before anything runs. A run goes into a store (``--out``, default
``runs/train``) as one run of the experiment runner: ``status.json`` says where it is, rerunning
the same command resumes it from its last checkpoint (after Ctrl-C, SIGTERM or a crash), a
complete run is not trained again, and ``--overwrite`` starts it over.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from pathlib import Path
from typing import Any

from moma.errors import ConfigError

NONE_WORDS = ("none", "null")


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _scalar(kind: type, optional: bool):
    def parse(text: str):
        if optional and text.lower() in NONE_WORDS:
            return None
        try:
            return _parse_bool(text) if kind is bool else kind(text)
        except ValueError:
            expected = {int: "an integer", float: "a number"}.get(kind, kind.__name__)
            raise argparse.ArgumentTypeError(f"expected {expected}{' or none' if optional else ''}, got {text!r}") from None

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
    the field's help and default. Returns the field names added (their defaults are None: given
    or not)."""
    hints = typing.get_type_hints(config_cls)
    names = []
    for f in dataclasses.fields(config_cls):
        if f.name in skip:
            continue
        hint = hints[f.name]
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        optional = origin in (typing.Union, types.UnionType) and type(None) in args
        if optional:
            hint = next(a for a in args if a is not type(None))
            origin, args = typing.get_origin(hint), typing.get_args(hint)
        default = f.default if f.default is not dataclasses.MISSING else None
        text = f.metadata.get("help", "") or f.name.replace("_", " ")
        help_text = f"{text} (default: {_show(default)})".replace("%", "%%")
        flag = "--" + f.name.replace("_", "-")
        if origin is tuple:
            parser.add_argument(flag, dest=f.name, type=_sequence(args[0]), nargs="+", default=None, metavar="N", help=help_text)
        elif hint in (int, float, bool, str):
            metavar = {int: "INT", float: "FLOAT", bool: "BOOL", str: "TEXT"}[hint] + ("|none" if optional else "")
            parser.add_argument(flag, dest=f.name, type=_scalar(hint, optional), default=None, metavar=metavar, help=help_text)
        else:  # pragma: no cover - a Config field of a type this CLI cannot parse
            raise TypeError(f"{config_cls.__qualname__}.{f.name}: no CLI option for type {hint}")
        names.append(f.name)
    return names


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(map(str, value))
    return "none" if value is None else str(value)


def register(sub) -> None:
    from moma.algorithms import LEARNERS, get_learner

    p = sub.add_parser("train", help="train one of the paper's imitation learners",
                       description="Train an imitation learner; each algorithm lists its Config's fields as options.")
    s = p.add_subparsers(dest="algorithm", metavar="ALGORITHM", required=True)
    for name in LEARNERS:
        cls = get_learner(name)
        doc = (sys.modules[cls.__module__].__doc__ or name).strip()
        q = s.add_parser(name, help=doc.split("\n")[0], description=doc.split("\n\n")[0],
                         formatter_class=argparse.RawDescriptionHelpFormatter)
        q.add_argument("--env", required=True, help="environment id, e.g. HalfCheetahBulletEnv-v0 (moma envs lists them)")
        if "demos" in cls.needs:
            q.add_argument("--demos", required=True, type=Path, help="demonstrations file (moma's .npz, or the paper's with --trusted)")
            q.add_argument("--trusted", action="store_true", help="allow pickle-based demo files (the paper's); only for files you trust")
            q.add_argument("--n-trajs", type=_scalar(int, False), default=None, metavar="K",
                           help="use the first K trajectories (default: all, or the config's n_trajectories)")
        q.add_argument("--seed", type=_scalar(int, False), default=0, metavar="INT", help="seed of all randomness (default 0)")
        q.add_argument("--out", type=Path, default=Path("runs") / "train", help="store folder; the run gets a folder of its own in it (default runs/train)")
        q.add_argument("--overwrite", action="store_true", help="start the run over when the store already holds it (default: resume or skip)")
        fields = add_config_options(q.add_argument_group(f"{name} config (moma.algorithms.{name}.Config)"), cls.Config)
        q.set_defaults(func=lambda args, name=name, fields=tuple(fields): run(args, name, fields))


def run(args: argparse.Namespace, name: str, fields: tuple[str, ...]) -> int:
    from moma.algorithms import get_learner
    from moma.console import console
    from moma.experiments import RunSpec, Store
    from moma.experiments.runner import execute_job, make_job
    from moma.threads import configure_threads

    cls = get_learner(name)
    overrides = {}
    for f in fields:
        v = getattr(args, f)
        if v is not None:
            overrides[f] = [x for part in v for x in part] if isinstance(v, list) else v
    if args.seed < 0:
        raise ConfigError(f"--seed must be at least 0, got {args.seed}")
    n_trajs = getattr(args, "n_trajs", None)
    if n_trajs is not None and n_trajs < 1:
        raise ConfigError(f"--n-trajs must be at least 1, got {n_trajs}")
    cls.config_for(args.env, **overrides)  # a bad value or range fails here, before any work
    demos = getattr(args, "demos", None)
    if demos is not None:  # before any run starts: moma.files says what is wrong with it
        from moma.files import open_regular

        open_regular(demos, "demonstrations file", "moma's .npz, or the paper's with --trusted").close()
    spec = RunSpec(name, args.env, seed=args.seed, data=None if demos is None else str(demos), n_trajectories=n_trajs,
                   overrides=overrides, trusted=bool(getattr(args, "trusted", False)))
    store = Store(args.out)
    run_dir = store.run_dir(spec.run_id)
    threads = configure_threads()  # one by default; $MOMA_THREADS to change it (moma.threads)
    # --overwrite empties the folder only once the run's lock is held (refused while another process has it)
    outcome = execute_job(make_job(spec, store, num_threads=threads, capture=False, overwrite=args.overwrite))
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
