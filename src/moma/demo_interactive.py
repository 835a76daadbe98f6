"""``moma demo``'s section of interactive imitation: DAgger against DAeQuIL on the forest, in about a minute."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

QUICK = {"dagger": {"rounds": 5, "updates_per_round": 1_500, "trajs_per_round": 5},
         "daequil": {"rounds": 5, "updates_per_round": 600, "f_updates_per_round": 300, "trajs_per_round": 5, "first_round_updates": 1_500}}
FULL = {"dagger": {"rounds": 10}, "daequil": {"rounds": 10}}


def section(ctx) -> str:
    """``moma demo``: DAgger against DAeQuIL on the forest, one seed, J after every round."""

    import moma
    from moma.console import console, progress_bar
    from moma.envs.forest import ForestDemonstrator
    from moma.evaluation import evaluate
    from moma.experiments.forest_figures import FOREST, forest_figure

    settings = QUICK if getattr(ctx, "quick", True) else FULL
    seed = int(getattr(ctx, "seed", 0))
    results, times = {}, {}
    with progress_bar("forest: DAgger and DAeQuIL", 2) as advance:
        for name, cls in (("dagger", moma.DAgger), ("daequil", moma.DAeQuIL)):
            t0 = time.time()
            learner = cls(FOREST, config=cls.config_for(FOREST, **settings[name]), seed=seed)
            results[name] = moma.train(learner, progress=False, verbose=False)
            times[name] = time.time() - t0
            advance(1)
    demo_j = evaluate(ForestDemonstrator(seed=seed), FOREST, n_episodes=20)
    out = Path(ctx.out) / "interactive-forest.png"
    forest_figure({name: r.learner.policy for name, r in results.items()}, out, seed=seed)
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
