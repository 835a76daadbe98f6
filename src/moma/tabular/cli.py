"""``moma bounds``: the bounds experiment of Table 1 on the paper's constructions, exactly."""

from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bounds",
        help="measure Table 1's imitation-gap bounds exactly on tabular MDPs",
        description=(
            "For each moment class (reward, off-policy Q, on-policy Q) find the largest imitation "
            "gap of a learner whose sup_f U_j is at most k eps on the paper's constructions "
            "(UNICYCLE, a trap, an H-recoverable chain), fit log-log slopes against T and print "
            "them beside Table 1. Exits with 1 when a slope misses Table 1 by more than --tolerance."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--T-min", type=int, default=5, help="smallest horizon T of the sweep")
    p.add_argument("--T-max", type=int, default=200, help="largest horizon T of the sweep")
    p.add_argument("--num-T", type=int, default=8, help="number of horizons, evenly spaced in log T")
    p.add_argument("--eps", type=float, nargs="+", default=[0.001, 0.002],
                   help="equilibrium accuracies eps (keep eps * T-max below 1)")
    p.add_argument("--H", type=int, default=2, help="recovery length of the H-recoverable MDP")
    p.add_argument("--tolerance", type=float, default=0.15,
                   help="largest allowed distance between a measured slope and Table 1's")
    p.add_argument("--out", type=pathlib.Path, default=None,
                   help="folder for bounds.png and bounds.md (nothing is written when omitted)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from moma.tabular.bounds import default_Ts, format_table, plot, run_bounds

    result = run_bounds(Ts=default_Ts(args.T_min, args.T_max, args.num_T), eps=args.eps, H=args.H,
                        tolerance=args.tolerance)
    table = format_table(result)
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        png = plot(result, args.out / "bounds.png")
        (args.out / "bounds.md").write_text(f"# Table 1, measured\n\n{table}\n\n![bounds]({png.name})\n")
        print(f"\nwrote {png} and {args.out / 'bounds.md'}")
    return 0 if result.ok else 1
