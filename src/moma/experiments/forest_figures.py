"""Pictures and the ``moma demo`` section of interactive imitation: the forest, DAgger vs DAeQuIL.

- ``forest_figure(policies, out)``: Figure 4 of the paper: the forest with the demonstrator's
  paths, a DAgger rollout and a DAeQuIL rollout, side by side.
- ``forest_figure_from_store(store_dir, out)``: the same from a ``moma reproduce forest`` store
  (the final policy of each algorithm's run of one seed).
- ``section(ctx)``: ``moma demo``'s quick forest comparison (a table and a PNG, about a minute).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

FOREST = "moma/Forest-v0"
COLORS = {"demonstrations": "tab:blue", "dagger": "tab:red", "daequil": "tab:purple"}


def rollout_path(policy: Any, env_id: str = FOREST, seed: int = 1_000_000) -> tuple[np.ndarray, float]:
    """One episode of ``policy`` on the forest: its (x, y) path and its score."""
    from moma.rollout import run_episodes

    episode = run_episodes(policy, env_id, 1, seed=seed)[0]
    return episode.trajectory.obs[:, :2], episode.ret


def forest_figure(policies: Mapping[str, Any], out: str | Path, n_demos: int = 20, seed: int = 0, title_suffix: str = "") -> Path:
    """Figure 4: panels of the forest with the demonstrations, then one rollout per policy.

    policies: name ("dagger", "daequil", ...) -> an actor (a ``MomaPolicy``). Writes a PNG."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from moma.envs.forest import ForestDemonstrator, render_forest
    from moma.rollout import run_episodes

    demonstrator = ForestDemonstrator(seed=seed)
    demos = run_episodes(demonstrator, FOREST, n_demos, seed=seed)
    fig, axes = plt.subplots(1, 1 + len(policies), figsize=(4.2 * (1 + len(policies)), 4.4))
    axes = np.atleast_1d(axes)
    demo_scores = [e.ret for e in demos]
    render_forest(demonstrator.forest, [e.trajectory.obs[:, :2] for e in demos], colors=[COLORS["demonstrations"]],
                  title=f"demonstrations (mean {np.mean(demo_scores):.0f})", ax=axes[0])
    for ax, (name, policy) in zip(axes[1:], policies.items()):
        path, score = rollout_path(policy)
        render_forest(demonstrator.forest, [path], colors=[COLORS.get(name, "black")],
                      title=f"{name} rollout (J = {score:.0f}){title_suffix}", ax=ax)
        ax.plot(path[-1, 0], path[-1, 1], "x", color="black", ms=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def forest_figure_from_store(store_dir: str | Path, out: str | Path | None = None, seed: int | None = None) -> Path:
    """Figure 4 from a forest store (``moma reproduce forest``): the final DAgger and DAeQuIL
    policies of one seed (default: the lowest seed both completed). Writes ``forest-figure4.png``
    into the store unless ``out`` says otherwise."""
    from moma.errors import DataError
    from moma.policies import load_policy

    store_dir = Path(store_dir)
    found: dict[int, dict[str, Path]] = {}
    for run in sorted((store_dir / "runs").glob("*")):
        spec_file, policy_file = run / "spec.json", run / "policy.zip"
        if not (spec_file.exists() and policy_file.exists()):
            continue
        spec = json.loads(spec_file.read_text())
        spec = spec.get("spec", spec)
        if spec.get("env") == FOREST and spec.get("algorithm") in ("dagger", "daequil"):
            found.setdefault(int(spec["seed"]), {})[spec["algorithm"]] = policy_file
    both = sorted(s for s, algs in found.items() if len(algs) == 2)
    if seed is None:
        if not both:
            raise DataError(f"{store_dir}: no seed with finished DAgger and DAeQuIL forest runs (policy.zip)")
        seed = both[0]
    if seed not in both:
        raise DataError(f"{store_dir}: seed {seed} has no finished DAgger and DAeQuIL forest runs (seeds with both: {both})")
    policies = {name: load_policy(found[seed][name]) for name in ("dagger", "daequil")}
    return forest_figure(policies, out or store_dir / "forest-figure4.png", title_suffix=f", seed {seed}")


# -- moma demo ------------------------------------------------------------------------------------------

#: The demo's shortened settings (the paper's: 10 rounds, 5e3 DAgger steps, 2e3 + 1e3 DAeQuIL steps,
#: and DAeQuIL's round 0 cloned for 5e3 steps as DAgger's).
QUICK = {"dagger": {"rounds": 5, "steps": 1_500, "trajs_per_round": 5},
         "daequil": {"rounds": 5, "pi_steps": 600, "f_steps": 300, "trajs_per_round": 5, "first_round_steps": 1_500}}
FULL = {"dagger": {"rounds": 10}, "daequil": {"rounds": 10}}


def section(ctx) -> str:
    """``moma demo``: DAgger against DAeQuIL on the forest, one seed, J after every round."""
    import torch

    from moma.algorithms import daequil, dagger
    from moma.console import console, progress_bar
    from moma.envs.forest import ForestDemonstrator
    from moma.evaluation import evaluate

    torch.set_num_threads(min(torch.get_num_threads(), 2))
    settings = QUICK if getattr(ctx, "quick", True) else FULL
    seed = int(getattr(ctx, "seed", 0))
    results, times = {}, {}
    with progress_bar("forest: DAgger and DAeQuIL", 2) as advance:
        for name, module in (("dagger", dagger), ("daequil", daequil)):
            t0 = time.time()
            cfg = module.config_for(FOREST, **settings[name])
            results[name] = module.train(FOREST, cfg, seed=seed, progress=False, log=None)
            times[name] = time.time() - t0
            advance(1)
    demo_j = evaluate(ForestDemonstrator(seed=seed), FOREST, n_episodes=20)
    out = Path(ctx.out) / "interactive-forest.png"
    forest_figure({name: r.policy for name, r in results.items()}, out, seed=seed)
    rounds = max(len(r.evals) for r in results.values())
    lines = ["## Interactive imitation: DAgger against DAeQuIL on the forest\n",
             f"Seed {seed}, {settings['dagger']['trajs_per_round']} trajectories per round, shortened training "
             f"({', '.join(f'{k}={v}' for k, v in settings['dagger'].items())} for DAgger; "
             f"{', '.join(f'{k}={v}' for k, v in settings['daequil'].items())} for DAeQuIL). J is the distance "
             "reached into the forest (the policies and the forest are deterministic, so one episode tells it); "
             f"the demonstrator scores {demo_j.mean:.1f} ± {demo_j.stderr:.1f} over 20 episodes.\n",
             "| round | " + " | ".join(f"J {name}" for name in results) + " |", "|---|" + "---|" * len(results)]
    for r in range(rounds):
        lines.append(f"| {r} | " + " | ".join(f"{res.evals[r]['mean']:.1f}" if r < len(res.evals) else "" for res in results.values()) + " |")
    means = {name: float(np.mean([e["mean"] for e in res.evals[1:]])) for name, res in results.items()}
    lines.append("| mean of rounds 1+ | " + " | ".join(f"**{means[name]:.1f}**" for name in results) + " |")
    better, worse = sorted(means, key=means.get, reverse=True)
    lines.append(f"\nTraining took {times['dagger']:.0f} s (DAgger) and {times['daequil']:.0f} s (DAeQuIL). "
                 f"In this run {better} got further on average over rounds 1+ ({means[better]:.1f} against "
                 f"{means[worse]:.1f}); one seed of shortened training decides little, and the paper's comparison is over "
                 "10 trials at full length (`moma reproduce forest --scale paper`). What to look for: DAgger regresses "
                 "the demonstrator's swerves, which go both ways, with MSE, so its mean action tends to point at the "
                 "tree; DAeQuIL matches moments (crash indicator, |heading change|), which a swerve either way "
                 "satisfies. Left: the demonstrations; then one rollout of each final policy.\n")
    lines.append("![forest: demonstrations, DAgger, DAeQuIL](interactive-forest.png)")
    console.print(f"forest: DAgger {means['dagger']:.1f}, DAeQuIL {means['daequil']:.1f} (mean J of rounds 1+)")
    return "\n".join(lines)
