"""``moma expert train | evaluate | convert`` and ``moma demos collect | inspect | convert``.

The ``moma demos`` group is registered here because collecting needs an expert; ``inspect`` and
``convert`` are ``moma.data.cli``'s, which reads files only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

EXPERT_HELP = "'paper' (the paper's released expert for --env), 'forest' (scripted), or a path to a zip or expert folder"
DEVICES = ("auto", "cpu", "cuda")  # moma.nets.DEVICES, without importing torch for --help
TRUSTED_HELP = "let SB3's loader unpickle an SB3 zip that moma cannot rebuild without it (it can run code: only for files you trust)"


def register(sub) -> None:
    p = sub.add_parser("expert", help="train, evaluate and convert experts", description="Train, evaluate and convert experts.")
    s = p.add_subparsers(dest="expert_command", metavar="ACTION", required=True)

    t = s.add_parser("train", help="train an SB3 expert with a preset (Tables 4 and 5 for Bullet tasks)")
    t.add_argument("env", help="environment id (see `moma envs`)")
    t.add_argument("--preset", default=None, help="expert preset (default: the environment's); see moma.experts.presets")
    t.add_argument("--steps", type=int, default=None, help="total environment steps (default: the preset's)")
    t.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    t.add_argument("--out", type=Path, default=None, help="output folder (default: experts/<env>)")
    t.add_argument("--checkpoint-every", type=int, default=50_000, help="steps between checkpoints (default 50000)")
    t.add_argument("--no-resume", action="store_true", help="start afresh even if checkpoints exist")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--trusted", action="store_true",
                   help="resume from checkpoints in --out that moma's expert training did not record writing "
                   "(SB3 unpickles them, which can run code: only for files you trust)")
    t.add_argument("--device", default="cpu", choices=DEVICES, help="where SB3 trains: auto (CUDA when present), cpu or cuda (default cpu)")
    t.set_defaults(func=_train)

    e = s.add_parser("evaluate", help="J(pi) of an expert or policy over N seeded episodes")
    e.add_argument("expert", help=EXPERT_HELP)
    e.add_argument("--env", required=True, help="environment id")
    e.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10, as the paper)")
    e.add_argument("--seed", type=int, default=None, help="seed of the first episode (default: moma's evaluation seed)")
    e.add_argument("--stochastic", action="store_true", help="sample actions instead of acting deterministically")
    e.add_argument("--trusted", action="store_true", help=TRUSTED_HELP)
    e.add_argument("--device", default="cpu", choices=DEVICES, help="where an SB3 expert acts: auto, cpu or cuda (default cpu)")
    e.set_defaults(func=_evaluate)

    c = s.add_parser("convert", help="convert a 2021 paper expert zip into a moma policy file")
    c.add_argument("expert", help=EXPERT_HELP)
    c.add_argument("--env", default=None, help="environment id (checks the spaces)")
    c.add_argument("--out", type=Path, required=True, help="output policy zip")
    c.add_argument("--trusted", action="store_true", help=TRUSTED_HELP)
    c.set_defaults(func=_convert)

    _register_demos(sub)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _register_demos(sub) -> None:
    from moma.data.cli import add_commands

    p = sub.add_parser("demos", help="collect, inspect and convert demonstrations", description="Demonstration files.")
    s = p.add_subparsers(dest="demos_command", metavar="ACTION", required=True)

    c = s.add_parser("collect", help="roll out an expert into a demonstration file (moma's format)")
    c.add_argument("--expert", required=True, help="'paper', 'forest', or a path to an expert zip or folder")
    c.add_argument("--env", required=True, help="environment id")
    c.add_argument("--n", type=_positive, default=25, help="number of trajectories (default 25)")
    c.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode k uses seed + k (default 0)")
    c.add_argument("--stochastic", action="store_true", help="sample the expert's actions instead of its deterministic ones")
    c.add_argument("--out", type=Path, required=True, help="output .npz file")
    c.add_argument("--trusted", action="store_true", help="let SB3's loader unpickle an expert zip moma cannot rebuild without it (it can run code)")
    c.set_defaults(func=_collect)
    add_commands(s)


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


def _train(args) -> int:
    from moma.console import console
    from moma.experts.train import train_expert

    out = args.out or Path("experts") / args.env.replace("/", "_")
    console.print(f"training an expert for {args.env} into {out} (resumes from its checkpoints)")
    train_expert(
        args.env,
        out,
        preset=args.preset,
        total_timesteps=args.steps,
        seed=args.seed,
        resume=not args.no_resume,
        checkpoint_every=args.checkpoint_every,
        progress_bar=not args.no_progress,
        trusted=args.trusted,
        device=args.device,
    )
    import json

    meta = json.loads((out / "expert.json").read_text())
    ev = meta.get("evaluation")
    if ev:
        console.print(f"final expert: J = {ev['mean']:.1f} +- {ev['stderr']:.1f} over {ev['n']} episodes")
    console.print(f"saved {out / 'expert.zip'}")
    return 0


def _evaluate(args) -> int:
    from moma.console import console, progress_bar
    from moma.envs.registry import expert_reads
    from moma.evaluation import DEFAULT_EVAL_SEED, evaluate
    from moma.experts import load_expert

    expert = load_expert(args.expert, args.env, trusted=args.trusted, device=args.device)
    actor_obs = expert_reads(args.env, expert)
    with progress_bar(f"evaluating on {args.env}", args.episodes) as advance:
        result = evaluate(
            expert,
            args.env,
            n_episodes=args.episodes,
            seed=DEFAULT_EVAL_SEED if args.seed is None else args.seed,
            deterministic=not args.stochastic,
            actor_obs=actor_obs,
            progress=advance,
        )
    console.print(str(result))
    console.print("returns: " + ", ".join(f"{r:.1f}" for r in result.returns))
    console.print(f"seeds: {result.seeds[0]}..{result.seeds[-1]}")
    return 0


def _convert(args) -> int:
    from moma.console import console
    from moma.experts import load_expert
    from moma.policies import MomaPolicy

    expert = load_expert(args.expert, args.env, trusted=args.trusted)
    if not isinstance(expert, MomaPolicy):
        raise SystemExit(f"moma: error: {args.expert} is a {type(expert).__name__}; only paper zips and moma policies convert")
    expert.save(args.out)
    console.print(f"saved {args.out} (load it with moma.policies.load_policy)")
    return 0
