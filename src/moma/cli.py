"""The ``moma`` command line.

Each part of moma adds its own subcommands through a ``register(subparsers)`` function in its own
``cli`` module (listed in ``_REGISTRARS``), so that this file stays a thin dispatcher. A subcommand
sets ``func(args) -> int | None`` on its parser. Errors print as one line; ``--debug`` shows the
traceback. SIGTERM (``kill``, a scheduler's preemption) stops a command as Ctrl-C does, so a run
records itself as interrupted, keeps its last checkpoint and resumes when the command is rerun.

The parser is lazy: ``moma --help`` lists the commands from ``COMMANDS`` without importing their
modules, and a command's module is imported only when that command is parsed, so ``moma --help``
imports neither torch nor Stable-Baselines3. An option that does not exist is refused with the
option it was probably meant to be ("did you mean"), from the learner's own options and the names
``moma.config.VOCABULARY`` replaced.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import functools
import importlib
import signal
import sys
import threading
import traceback
from typing import Callable

# Modules whose register(subparsers) adds subcommands, in the order --help lists them.
_REGISTRARS = [
    "moma.envs.cli",
    "moma.experts.cli",
    "moma.tabular.cli",
    "moma.experiments.cli",
    "moma.experiments.train_cli",
    "moma.results",
    "moma.demo",
]

#: The commands each registrar adds, with their one-line help, for ``moma --help`` (a test checks
#: them against the registrars). A registrar not listed here is imported when the parser is built.
COMMANDS: dict[str, dict[str, str]] = {
    "moma.envs.cli": {"envs": "list the environments moma knows"},
    "moma.experts.cli": {"expert": "train, evaluate and convert experts",
                         "demos": "collect, inspect and convert demonstrations"},
    "moma.tabular.cli": {"bounds": "measure Table 1's imitation-gap bounds exactly on tabular MDPs"},
    "moma.experiments.cli": {
        "reproduce": "run (or resume) the sweep behind one of the paper's figures, then build its report",
        "report": "build the plots and the markdown/HTML report of a results store",
    },
    "moma.experiments.train_cli": {"train": "train one of the paper's imitation learners"},
    "moma.results": {"results": "the results tree: records of finished runs"},
    "moma.demo": {"demo": "the main job: expert, demonstrations, evaluation and a report, in minutes"},
}


class MomaParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` that fills itself when first parsed or shown (``lazy``: a command's
    module registering it, ``COMMANDS``; a learner's options, ``moma train NAME``), and whose unknown
    options get a "did you mean" naming the right one. Its subparsers are its kind."""

    lazy: Callable[[], None] | None = None  # what fills this parser, until it is filled
    #: the learner whose options these are (``moma train NAME``), for its names in ``VOCABULARY``
    vocabulary_owner: str | None = None

    def populate(self) -> None:
        fill, self.lazy = self.lazy, None
        if fill is not None:
            fill()

    def parse_known_args(self, args=None, namespace=None):
        self.populate()
        namespace, extras = super().parse_known_args(args, namespace)
        if extras and self._subparsers is None:  # a leaf: nothing after it may take them
            self.error(unrecognized(self, extras))
        return namespace, extras

    def format_help(self) -> str:
        self.populate()
        return super().format_help()


def unrecognized(parser: argparse.ArgumentParser, extras: list[str]) -> str:
    """argparse's "unrecognized arguments" line, with the option each unknown one probably meant."""
    from moma.config import related_names

    known = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    hints = []
    for arg in extras:
        if not arg.startswith("--"):
            continue
        flag = arg.split("=", 1)[0]
        name = flag[2:].replace("-", "_")
        owner = getattr(parser, "vocabulary_owner", None)
        same = ["--" + n.replace("_", "-") for n in related_names(name, owner)]
        guesses = [o for o in same if o in known] or difflib.get_close_matches(flag, known, n=2, cutoff=0.6)
        if guesses:
            hints.append(f"{flag}: did you mean {' or '.join(guesses)}?")
    line = f"unrecognized arguments: {' '.join(extras)}"
    return line + ("; " + "; ".join(hints) if hints else "")


class _Into:
    """What a registrar's ``register`` sees when its commands already stand in the parser: its
    ``add_parser`` returns the placeholder and gives it the registrar's settings."""

    def __init__(self, action: argparse._SubParsersAction):
        self.action = action

    def add_parser(self, name: str, **kwargs):
        parser = self.action.choices.get(name)
        if parser is None:
            return self.action.add_parser(name, **kwargs)
        kwargs.pop("help", None)  # moma --help showed COMMANDS' line
        for key, value in kwargs.items():  # description, formatter_class, ...
            setattr(parser, key, value)
        return parser


_threads_set = False


def _configure_threads() -> None:
    """moma's torch threads, once, before anything loads torch: the wait policy applies only to a
    torch loaded after it (moma.threads says why one thread per process is the default)."""
    global _threads_set
    if not _threads_set:
        from moma.threads import configure_threads

        configure_threads()
        _threads_set = True


def _register(module: str, action: argparse._SubParsersAction) -> None:
    _configure_threads()  # a command's module may load torch
    for name in COMMANDS[module]:
        placeholder = action.choices.get(name)
        if placeholder is not None:
            placeholder.lazy = None  # before register: it adds to the placeholders
    importlib.import_module(module).register(_Into(action))


def build_parser(lazy: bool = True) -> argparse.ArgumentParser:
    """The ``moma`` parser; ``lazy=False`` imports every command's module now (the whole parser)."""
    parser = MomaParser(
        prog="moma",
        description="moma: game-theoretic imitation learning (Swamy et al., ICML 2021).",
    )
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _REGISTRARS:
        if lazy and name in COMMANDS:
            for command, help_text in COMMANDS[name].items():
                sub.add_parser(command, help=help_text).lazy = functools.partial(_register, name, sub)
            continue
        _configure_threads()  # the module may load torch
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name == name:  # that part of moma is not written yet
                continue
            raise
        module.register(sub)
    return parser


def _version() -> str:
    from moma import __version__

    return f"moma {__version__}"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, so it unwinds as an interrupt does."""


def _raise_terminated(signum, frame):
    raise Terminated(f"signal {signum}")


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """While the command runs, SIGTERM raises ``Terminated`` (the main thread only can install it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()  # lazy: a command's module loads when it is parsed, after the threads are set
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    _configure_threads()
    try:
        with _sigterm_as_interrupt():
            code = args.func(args)
    except Terminated:
        print("moma: terminated (SIGTERM); rerun the command to resume", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("moma: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # one readable line unless --debug
        if args.debug:
            traceback.print_exc()
        else:
            kind = type(err).__name__
            print(f"moma: error: {kind}: {err}", file=sys.stderr)
            print("  (run with --debug for the traceback)", file=sys.stderr)
        return 1
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
