"""``moma demos inspect | convert``: demonstration files, read and written by ``moma.data`` alone.

``moma demos collect`` needs an expert, so it is ``moma.experts.cli``'s, which puts these two in
the ``moma demos`` group beside it (``add_commands``): this layer never imports the experts.
"""

from __future__ import annotations


def add_commands(s) -> None:
    """Add ``inspect`` and ``convert`` to the subcommands ``s`` of ``moma demos``."""
    i = s.add_parser("inspect", help="a table of a demonstration file's trajectories: shapes, lengths, returns")
    i.add_argument("file", help="a .npz file (moma's or the paper's format) or minari:<dataset id>")
    i.add_argument("--trusted", action="store_true", help="allow the paper's pickle-based format (it can run code)")
    i.add_argument("--env", default=None, help="also check every trajectory against this environment's spaces")
    i.set_defaults(func=_inspect)

    v = s.add_parser("convert", help="convert demonstrations to moma's pickle-free format, or to a Minari dataset")
    v.add_argument("file", help="input: a .npz file or minari:<dataset id>")
    v.add_argument("--out", required=True, help="output .npz file, or minari:<dataset id> to export to Minari")
    v.add_argument("--trusted", action="store_true", help="allow the paper's pickle-based format (it can run code)")
    v.add_argument("--env", default=None, help="check against this environment (and name it in a Minari export)")
    v.set_defaults(func=_convert)


def _inspect(args) -> int:
    import numpy as np
    from rich.table import Table

    from moma.console import console
    from moma.data import load_demos

    d = load_demos(args.file, trusted=args.trusted, env_id=args.env)
    console.print(repr(d))
    if d.meta:
        console.print("metadata: " + ", ".join(f"{k}={v}" for k, v in d.meta.items()))
    table = Table()
    for col in ("#", "length", "final obs", "ending", "return", "seed"):
        table.add_column(col, justify="right")
    for i, t in enumerate(d):
        ending = "terminated" if t.terminated else "truncated" if t.truncated else "unknown"
        ret = t.ret
        table.add_row(
            str(i), str(len(t)), "yes" if t.has_final_obs else "no", ending,
            "" if ret is None else f"{ret:.1f}", str(t.meta.get("seed", "")),
        )
    console.print(table)
    r = d.returns
    if np.isfinite(r).any():
        console.print(f"return: mean {np.nanmean(r):.1f}, std {np.nanstd(r):.1f}")
    console.print(f"obs {d.obs_shape}, actions {'discrete' if d.discrete else d.act_shape}, {d.n_steps} steps")
    if args.env:
        console.print(f"every trajectory fits {args.env}")
    return 0


def _convert(args) -> int:
    from moma.console import console
    from moma.data import load_demos, save_demos

    d = load_demos(args.file, trusted=args.trusted, env_id=args.env)
    if str(args.out).startswith("minari:"):
        from moma.data.minari_io import export_minari

        export_minari(d, str(args.out)[len("minari:"):], env_id=args.env or d.env_id)
    else:
        save_demos(d, args.out)
    console.print(f"wrote {args.out}: {len(d)} trajectories")
    return 0
