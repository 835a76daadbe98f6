"""``moma demo``'s offline section: behavioural cloning against AdVIL on the demo's CartPole
demonstrations, with J against the number of trajectories (the paper's offline figure, small).

Both learners see only the demonstrations; each is trained on the first 1, 2 and 5 (quick)
or 1, 2, 5 and 10 trajectories, two seeds stacked in one process, then evaluated with 10
episodes per seed. The numbers in the table are measured here, every time.
"""

from __future__ import annotations

import time

import numpy as np


def section(ctx) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from moma.algorithms import advil, bc
    from moma.algorithms import offline as O
    from moma.data import load_demos
    from moma.evaluation import evaluate

    dataset = load_demos(ctx.demos_path)
    sizes = [k for k in ((1, 2, 5) if ctx.quick else (1, 2, 5, 10)) if k <= len(dataset)]
    seeds = [ctx.seed, ctx.seed + 1]
    configs = {
        "BC": (bc, bc.Config(steps=1500 if ctx.quick else 5000, progress=False)),
        # AdVIL's Table 11 settings, with fewer steps and a faster policy for a one-minute demo
        "AdVIL": (advil, advil.Config(steps=600 if ctx.quick else 4000, batch_size=128 if ctx.quick else 256, lr=1e-3, progress=False)),
    }
    results: dict[str, dict[int, list[float]]] = {name: {} for name in configs}
    seconds: dict[str, float] = {name: 0.0 for name in configs}
    for k in sizes:
        data = O.prepare_data(dataset.first(k), ctx.env_id)
        for name, (module, cfg) in configs.items():
            t0 = time.time()
            learner = getattr(module, name).train_stacked(cfg, data, seeds)
            seconds[name] += time.time() - t0
            results[name][k] = [evaluate(learner.policy(i), ctx.env_id, n_episodes=10, seed=10_000 + 100 * i).mean
                                for i in range(len(seeds))]
    expert = ctx.facts.get("expert_return")
    random_return = ctx.facts.get("random_return")

    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for name, color in (("BC", "tab:blue"), ("AdVIL", "tab:red")):
        means = [np.mean(results[name][k]) for k in sizes]
        ses = [np.std(results[name][k], ddof=1) / np.sqrt(len(seeds)) for k in sizes]
        ax.errorbar(sizes, means, yerr=ses, marker="o", capsize=3, label=name, color=color)
    if expert is not None:
        ax.axhline(expert, ls="--", color="k", lw=1, label="expert")
    if random_return is not None:
        ax.axhline(random_return, ls=":", color="gray", lw=1, label="random")
    ax.set_xlabel("expert trajectories")
    ax.set_ylabel("J (10 episodes, mean over seeds)")
    ax.set_title(f"offline imitation on {ctx.env_id}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(ctx.out / "offline.png", dpi=110)
    plt.close(fig)

    rows = "\n".join(
        f"| {k} | " + " | ".join(f"{np.mean(results[n][k]):.1f} ± {np.std(results[n][k], ddof=1) / np.sqrt(len(seeds)):.1f}"
                                 for n in configs) + " |"
        for k in sizes
    )
    steps = {n: c.steps for n, (_, c) in configs.items()}
    return (
        "## Offline imitation\n\n"
        f"Behavioural cloning and AdVIL trained on the first K CartPole demonstrations only (no environment "
        f"during training), seeds {seeds} stacked in one process ({steps['BC']} BC steps, {steps['AdVIL']} AdVIL "
        f"steps at batch {configs['AdVIL'][1].batch_size} with a policy learning rate of 1e-3 instead of Table 11's 8e-6, so that it "
        f"learns within a demo's minute), each evaluated with 10 episodes; mean ± standard error over seeds"
        + (f"; the expert scores {expert:.0f}" if expert is not None else "") + ".\n\n"
        "| K | BC | AdVIL |\n|---|---|---|\n" + rows + "\n\n"
        f"Training time: BC {seconds['BC']:.1f} s, AdVIL {seconds['AdVIL']:.1f} s (all sizes and seeds).\n\n"
        "![offline](offline.png)"
    )
