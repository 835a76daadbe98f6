"""``moma reproduce FIGURE`` and ``moma report DIR``."""

from __future__ import annotations

import argparse
import sys

from moma.experiments.executors import EXECUTORS
from moma.experiments.registry import SCALES, figure_names


def register(subparsers: argparse._SubParsersAction) -> None:
    names = figure_names()
    rep = subparsers.add_parser(
        "reproduce",
        help="run (or resume) the sweep behind one of the paper's figures, then build its report",
        description="Run the sweep behind a figure of the paper into a results store, skipping runs "
        "already complete and resuming interrupted ones from their checkpoints, then build the "
        "report. Safe to stop at any time (Ctrl-C, kill) and to run again.",
    )
    rep.add_argument("figure", choices=names, metavar="FIGURE", help=f"which figure: {', '.join(names)}")
    rep.add_argument("--scale", choices=SCALES, default="quick",
                     help="quick: a small grid with short training, minutes; paper: the paper's full grid "
                     "(default: %(default)s)")
    rep.add_argument("--executor", choices=EXECUTORS, default="local",
                     help="inprocess: one run after the other in this process (debugging); local: a pool "
                     "of worker processes on this machine; ray: Ray tasks, needs moma-il[ray] "
                     "(default: %(default)s)")
    rep.add_argument("--ray-address", metavar="ADDR", default=None,
                     help="address of a running Ray cluster (e.g. 'auto' or 'ray://host:10001'); "
                     "default: start a local Ray with --workers CPUs")
    rep.add_argument("--workers", type=_positive, default=None, metavar="N",
                     help="worker processes (local) or CPUs (local Ray); default: one per core")
    rep.add_argument("--out", metavar="DIR", default=None,
                     help="the results store (default: moma-runs/FIGURE-SCALE)")
    rep.add_argument("--retries", type=_nonnegative, default=1, metavar="N",
                     help="times a run whose worker process died is tried again (default: %(default)s)")
    rep.add_argument("--no-progress", action="store_true", help="no progress bar (for logs and CI)")
    rep.add_argument("--trusted", action="store_true",
                     help="read the paper's data files found even when their SHA-256 is not the release's "
                     "(they store pickled objects, which can run code: only for files you trust); "
                     "without it such a file is refused")
    rep.set_defaults(func=_reproduce)

    report = subparsers.add_parser(
        "report",
        help="build the plots and the markdown/HTML report of a results store",
        description="Build DIR/report/report.md, index.html and the plots from the complete runs of "
        "a results store; safe while a sweep is still writing it.",
    )
    report.add_argument("dir", metavar="DIR", help="the results store (the --out of moma reproduce)")
    report.add_argument("--out", metavar="DIR", default=None, help="where to write the report (default: DIR/report)")
    report.set_defaults(func=_report)


def _reproduce(args: argparse.Namespace) -> int:
    from moma.experiments.runner import reproduce_figure

    workers = _local_ray_workers(args) if args.executor == "ray" else args.workers

    try:
        summary, report = reproduce_figure(
            args.figure, args.scale, args.executor, args.out, workers=workers,
            ray_address=args.ray_address, retries=args.retries, progress=not args.no_progress,
            trusted=args.trusted,
        )
    except KeyboardInterrupt:
        print("stopped: finished runs are kept; run the same command again to resume", file=sys.stderr)
        raise
    print(summary.describe())
    print(f"report: {report} (and {report.with_name('index.html')})")
    return 0 if summary.ok else 1


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from moma.experiments.report import build_report
    from moma.experiments.store import Store

    if not Store(args.dir).runs_dir.is_dir():
        print(f"moma: error: {args.dir} is not a results store (no runs/ folder)", file=sys.stderr)
        return 1
    path = build_report(args.dir, args.out)
    print(f"report: {path} (and {Path(path).with_name('index.html')})")
    return 0


def _local_ray_workers(args: argparse.Namespace) -> int | None:
    """--workers for a local Ray: at most one per core, as the local pool (a warning says so)."""
    from moma.threads import available_cores

    cores = available_cores()
    if args.ray_address is None and args.workers is not None and args.workers > cores:
        print(f"moma: warning: {args.workers} Ray workers asked for on {cores} cores: starting Ray with {cores} CPUs, "
              "so that the runs never hold more threads than there are cores", file=sys.stderr)
        return cores
    return args.workers


def _integer(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
    return value


def _positive(text: str) -> int:
    return _integer(text, 1)


def _nonnegative(text: str) -> int:
    return _integer(text, 0)
