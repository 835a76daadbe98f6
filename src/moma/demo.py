"""``moma demo``: the main job, a complete end-to-end run in a few minutes on 2 cores.

It needs no external file and no network. In order, it

1. trains a CartPole expert with PPO (or reuses the one cached from an earlier run),
2. collects demonstrations from it in moma's format, and checks they load back,
3. evaluates the expert and a uniformly random policy on seeded episodes,
4. runs the sections that the other parts of moma contribute (``SECTIONS``), each skipped with a
   note when its part is not installed,
5. writes ``report.md`` with PNG plots into the output folder, and prints where it is.
"""

from __future__ import annotations

import importlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

DEMO_ENV = "CartPole-v1"
EXPERT_STEPS = 60_000  # enough for PPO with RL Zoo's settings to reach 500 on CartPole

# Sections that the other parts of moma add: "module:function", each called with the context and
# returning markdown. A module that does not exist yet is skipped with a note.
SECTIONS: dict[str, tuple[str, str]] = {
    "forest": ("forest navigation", "moma.demo:forest_section"),
    "offline": ("offline imitation", "moma.demo_offline:section"),
    "online": ("online imitation", "moma.demo_online:section"),
    "interactive": ("interactive imitation", "moma.demo_interactive:section"),
    "bounds": ("the bounds of Table 1", "moma.demo:bounds_section"),
}


@dataclass
class DemoContext:
    out: Path
    quick: bool
    seed: int
    env_id: str = DEMO_ENV
    expert: Any = None
    expert_dir: Path | None = None
    demos_path: Path | None = None
    facts: dict[str, Any] = field(default_factory=dict)


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="the main job: expert, demonstrations, evaluation and a report, in minutes",
        description="Train or reuse a CartPole expert, collect demonstrations, evaluate, and write a report.",
    )
    p.add_argument("--out", type=Path, default=Path("moma-demo"), help="output folder (default ./moma-demo)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--retrain", action="store_true", help="train the expert again instead of reusing the cached one")
    p.add_argument("--expert-dir", type=Path, default=None, help="where the demo expert is cached (default: moma's cache)")
    p.add_argument("--full", action="store_true", help="larger budgets for the algorithm sections")
    p.add_argument("--expert-steps", type=int, default=EXPERT_STEPS,
                   help=f"PPO steps of the CartPole expert when it is trained (default {EXPERT_STEPS:,}; fewer gives a weaker expert)")
    p.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        help=f"comma-separated sections to run after the core steps (default: all of {','.join(SECTIONS)})",
    )
    p.set_defaults(func=_run)


def _run(args) -> int:
    sections = [name.strip() for name in args.sections.split(",") if name.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        from moma.errors import ConfigError

        raise ConfigError(f"--sections: unknown {', '.join(unknown)}; expected some of {', '.join(SECTIONS)}")
    if args.expert_steps < 1:
        from moma.errors import ConfigError

        raise ConfigError(f"--expert-steps must be at least 1, got {args.expert_steps}")
    report = run_demo(
        args.out, seed=args.seed, retrain=args.retrain, expert_dir=args.expert_dir, quick=not args.full, sections=sections,
        expert_steps=args.expert_steps,
    )
    from moma.console import console

    console.print(f"\n[bold green]demo finished[/]: report at {report}")
    return 0


def run_demo(
    out: Path,
    seed: int = 0,
    retrain: bool = False,
    expert_dir: Path | None = None,
    quick: bool = True,
    sections: list[str] | None = None,
    expert_steps: int = EXPERT_STEPS,
) -> Path:
    from moma.console import console, progress_bar
    from moma.data import load_demos, save_demos
    from moma.evaluation import evaluate
    from moma.experts import collect_demos, load_expert
    from moma.experts.train import train_expert
    from moma.paths import cache_dir


    from moma.threads import configure_threads

    configure_threads()  # one thread by default (moma.threads: what a second thread costs beside other work)
    start = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = DemoContext(out=out, quick=quick, seed=seed)
    ctx.expert_dir = Path(expert_dir) if expert_dir else cache_dir() / "demo-expert" / DEMO_ENV
    md = [f"# moma demo\n", f"Environment: `{DEMO_ENV}`, seed {seed}.\n"]

    # 1. the expert ------------------------------------------------------------------------------
    console.rule("1. expert")
    cached = (ctx.expert_dir / "expert.json").exists() and not retrain
    if cached:
        console.print(f"reusing the cached expert in {ctx.expert_dir} (--retrain to train it again)")
        expert = load_expert(ctx.expert_dir, DEMO_ENV)
    else:
        console.print(f"training a PPO expert for {DEMO_ENV} ({expert_steps} steps, RL Zoo settings) into {ctx.expert_dir}")
        expert = train_expert(
            DEMO_ENV,
            ctx.expert_dir,
            total_timesteps=expert_steps,
            seed=seed,
            resume=not retrain,
            eval_episodes=0,
            checkpoint_every=10_000,  # an interrupted demo resumes its expert
        )
    ctx.expert = expert
    meta = json.loads((ctx.expert_dir / "expert.json").read_text())
    md.append(f"## 1. Expert\n\nPPO, preset `{meta['preset']}`, {meta['total_timesteps']} steps, seed {meta['seed']}"
              f" ({'reused from the cache' if cached else 'trained in this run'}).\n")

    # 2. demonstrations --------------------------------------------------------------------------
    console.rule("2. demonstrations")
    n_demos = 10
    with progress_bar(f"collecting {n_demos} demonstrations", n_demos) as advance:
        demos = collect_demos(expert, DEMO_ENV, n_demos, seed=seed, progress=advance)
    ctx.demos_path = save_demos(demos, out / "demos.npz")
    reloaded = load_demos(ctx.demos_path, env_id=DEMO_ENV)
    assert reloaded.n_steps == demos.n_steps
    console.print(repr(reloaded))
    md.append(
        f"## 2. Demonstrations\n\n{len(demos)} trajectories, {demos.n_steps} steps, saved to `demos.npz` (moma's "
        f"pickle-free format) and checked on reload against the environment's spaces. Returns: "
        f"{', '.join(f'{r:.0f}' for r in demos.returns)}.\n"
    )

    # 3. evaluation ------------------------------------------------------------------------------
    console.rule("3. evaluation")
    from moma.envs import make_env

    space = make_env(DEMO_ENV).action_space
    rng = np.random.default_rng(seed)
    random_policy = lambda obs: rng.integers(space.n, size=len(obs))  # noqa: E731
    results = {}
    for name, actor in (("expert", expert), ("random", random_policy)):
        with progress_bar(f"evaluating the {name}", 10) as advance:
            results[name] = evaluate(actor, DEMO_ENV, n_episodes=10, progress=advance)
        console.print(f"{name}: {results[name]}")
    ctx.facts["expert_return"] = results["expert"].mean
    ctx.facts["random_return"] = results["random"].mean
    _bar_plot(out / "evaluation.png", {k: v for k, v in results.items()}, f"J on {DEMO_ENV} (10 seeded episodes)")
    md.append("## 3. Evaluation\n\n| policy | J (mean) | std | std. error | episodes | seeds |\n|---|---|---|---|---|---|")
    for name, r in results.items():
        md.append(f"| {name} | {r.mean:.1f} | {r.std:.1f} | {r.stderr:.1f} | {r.n} | {r.seeds[0]}..{r.seeds[-1]} |")
    md.append("\n![evaluation](evaluation.png)\n")

    # 4. the other parts' sections ---------------------------------------------------------------
    for name in SECTIONS if sections is None else sections:
        title, target = SECTIONS[name]
        console.rule(title)
        fn = _resolve(target)
        if fn is None:
            note = f"_not available yet: `{target.split(':')[0]}` is not part of this installation._"
            console.print(f"skipped: {note}")
            md.append(f"## {title.capitalize()}\n\n{note}\n")
            continue
        t0 = time.time()
        section = fn(ctx).strip()
        if not section.startswith("#"):
            section = f"## {title.capitalize()}\n\n{section}"
        md.append(section + f"\n\n_({time.time() - t0:.0f} s)_\n")

    md.append(f"\n---\nTotal time: {time.time() - start:.0f} s.\n")
    from moma.io import atomic_write_text

    report = out / "report.md"
    atomic_write_text(report, "\n".join(md))
    return report


def _resolve(target: str) -> Callable | None:
    module_name, fn_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and module_name.startswith(err.name):
            return None
        raise
    return getattr(module, fn_name, None)


def bounds_section(ctx: DemoContext) -> str:
    """The measured slopes of Table 1, from the exact tabular toolkit."""
    bounds = _resolve("moma.tabular.bounds:demo_section")
    if bounds is None:
        return "## The bounds of Table 1\n\n_not available yet: `moma.tabular` is not part of this installation._"
    return bounds(ctx.out, quick=ctx.quick)


def forest_section(ctx: DemoContext) -> str:
    """The forest of Appendix D with the scripted demonstrator's trajectories drawn on it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from moma.envs.forest import ForestDemonstrator, render_forest
    from moma.experts import collect_demos

    demonstrator = ForestDemonstrator(seed=ctx.seed)
    demos = collect_demos(demonstrator, "moma/Forest-v0", 20 if ctx.quick else 50, seed=ctx.seed)
    fig = render_forest(demonstrator.forest, [t.obs[:, :2] for t in demos], title="forest: the demonstrator's paths")
    fig.savefig(ctx.out / "forest.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    r = demos.returns
    return (
        "## Forest navigation\n\n"
        f"The scripted demonstrator over {len(demos)} episodes: mean score {r.mean():.1f} "
        f"(std {r.std():.1f}; the paper's demonstrator: about 65). Its swerves go both ways, which is why "
        "regressing the mean action flies into trees.\n\n![forest](forest.png)"
    )


def _bar_plot(path: Path, results: dict, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 3))
    names = list(results)
    ax.bar(names, [results[n].mean for n in names], yerr=[results[n].stderr for n in names], capsize=4, color=["tab:green", "tab:gray"])
    ax.set_ylabel("J (return)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
