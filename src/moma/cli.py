"""The ``moma`` command line.

Each part of moma adds its own subcommands through a ``register(subparsers)`` function in its own
``cli`` module (listed in ``_REGISTRARS``), so that this file stays a thin dispatcher. A subcommand
sets ``func(args) -> int | None`` on its parser. Errors print as one line; ``--debug`` shows the
traceback. SIGTERM (``kill``, a scheduler's preemption) stops a command as Ctrl-C does, so a run
records itself as interrupted, keeps its last checkpoint and resumes when the command is rerun.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
import traceback

# Modules whose register(subparsers) adds subcommands, in the order --help lists them.
_REGISTRARS = [
    "moma.envs.cli",
    "moma.experts.cli",
    "moma.data.cli",
    "moma.tabular.cli",
    "moma.experiments.cli",
    "moma.experiments.train_cli",
    "moma.results",
    "moma.demo",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="moma",
        description="moma: game-theoretic imitation learning (Swamy et al., ICML 2021).",
    )
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _REGISTRARS:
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
    from moma.threads import configure_threads

    # First, before anything loads torch: the wait policy applies only to a torch loaded after it
    # (moma.threads says why one thread per process is the default).
    configure_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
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
