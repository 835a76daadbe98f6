"""``moma demos collect | inspect | convert``."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("demos", help="collect, inspect and convert demonstrations", description="Demonstration files.")
    s = p.add_subparsers(dest="demos_command", metavar="ACTION", required=True)

    c = s.add_parser("collect", help="roll out an expert into a demonstration file (moma's format)")
    c.add_argument("--expert", required=True, help="'paper', 'forest', or a path to an expert zip or folder")
    c.add_argument("--env", required=True, help="environment id")
    c.add_argument("--n", type=int, default=25, help="number of trajectories (default 25)")
    c.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode k uses seed + k (default 0)")
    c.add_argument("--stochastic", action="store_true", help="sample the expert's actions instead of its deterministic ones")
    c.add_argument("--out", type=Path, required=True, help="output .npz file")
    c.add_argument("--trusted", action="store_true", help="let SB3's loader unpickle an expert zip moma cannot rebuild without it (it can run code)")
    c.set_defaults(func=_collect)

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


def _collect(args) -> int:
    from moma.console import console, progress_bar
    from moma.data import save_demos
    from moma.experts import collect_demos, load_expert

    expert = load_expert(args.expert, args.env, trusted=args.trusted)
    with progress_bar(f"collecting {args.n} trajectories on {args.env}", args.n) as advance:
        dataset = collect_demos(expert, args.env, args.n, seed=args.seed, deterministic=not args.stochastic, progress=advance)
    save_demos(dataset, args.out)
    r = dataset.returns
    console.print(f"saved {args.out}: {len(dataset)} trajectories, {dataset.n_steps} steps, return {r.mean():.1f} +- {r.std():.1f}")
    return 0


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
