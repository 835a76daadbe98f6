"""``moma demo``'s online section: a short AdRIL and SQIL run (soft Q-learning) on CartPole.

Both learners are the library's own (``moma.algorithms.adril`` / ``sqil`` through the sweep
runner's store), on the demo's CartPole demonstrations, with a budget that fits in about a minute
on 2 cores. The section says plainly what is short: the paper's learners train for 500k steps and
its discrete settings (SB3's DQN defaults, rounds of 25k steps) would show nothing in a minute,
so the demo uses faster DQN settings and 1000-step rounds, stated in the table.
"""

from __future__ import annotations

import time

import numpy as np

# Quick settings (named in the report): DQN learns CartPole in a few thousand steps with a
# frequent target update and a larger learning rate than SB3's defaults.
QUICK = dict(steps=4_000, eval_every=1_000, eval_episodes=5, dqn_lr=1e-3, dqn_target_update_interval=250,
             dqn_train_freq=1, dqn_batch_size=64, dqn_learning_starts=200, buffer_size=20_000)
FULL = dict(QUICK, steps=20_000, eval_every=2_000, eval_episodes=10)


def section(ctx) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from moma.experiments import RunSpec, Store
    from moma.experiments.runner import execute_job, make_job
    from moma.logging import read_jsonl

    if ctx.demos_path is None:
        return "No demonstrations were collected, so the online learners did not run."
    overrides = QUICK if ctx.quick else FULL
    store = Store(ctx.out / "online-runs")
    curves, times, notes = {}, {}, {}
    # AdRIL in rounds of 1000 steps with one learning-rate decay, the loop this quick task was tuned with
    for algo, extra in (("adril", {"f_update_every": 1_000, "restart_every": None}), ("sqil", {})):
        spec = RunSpec(algo, ctx.env_id, seed=ctx.seed, data=str(ctx.demos_path), n_trajectories=5, overrides={**overrides, **extra})
        t0 = time.time()
        outcome = execute_job(make_job(spec, store, num_threads=1, capture=True))
        times[algo] = time.time() - t0
        if outcome["state"] not in ("complete",):
            notes[algo] = outcome.get("error", outcome["state"])
            continue
        curves[algo] = read_jsonl(store.run_dir(spec.run_id) / "evals.jsonl")

    expert, rand = ctx.facts.get("expert_return"), ctx.facts.get("random_return")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for algo, evals in curves.items():
        x = np.array([e["step"] for e in evals])
        m = np.array([e["mean"] for e in evals])
        se = np.array([e["se"] for e in evals])
        ax.plot(x, m, marker="o", label=algo)
        ax.fill_between(x, m - se, m + se, alpha=0.2)
    if expert is not None:
        ax.axhline(expert, color="k", ls="--", label="expert")
    if rand is not None:
        ax.axhline(rand, color="gray", ls=":", label="random")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("J (mean of evaluation episodes)")
    ax.set_title(f"Online imitation on {ctx.env_id} (5 demonstrations, seed {ctx.seed})")
    ax.legend()
    fig.tight_layout()
    png = ctx.out / "online.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)

    steps = sorted({e["step"] for evals in curves.values() for e in evals})
    lines = [
        f"AdRIL and SQIL (soft Q-learning: SB3's DQN with a Boltzmann policy) on {ctx.env_id} with 5 of the demo's "
        f"demonstrations, {overrides['steps']:,} environment steps each, evaluated every "
        f"{overrides['eval_every']:,} steps on {overrides['eval_episodes']} episodes. **This is a short run**: the paper's "
        f"online learners train for 500k steps; to show learning in a minute the demo uses quicker DQN settings "
        f"({', '.join(f'{k}={v}' for k, v in overrides.items() if k.startswith('dqn_'))}) and AdRIL rounds of 1000 steps.",
        "",
        "| steps | " + " | ".join(f"{a} J ± se" for a in curves) + " |",
        "|---|" + "---|" * len(curves),
    ]
    for s in steps:
        cells = []
        for algo, evals in curves.items():
            e = next((e for e in evals if e["step"] == s), None)
            cells.append("" if e is None else f"{e['mean']:.1f} ± {e['se']:.1f}")
        lines.append(f"| {s:,} | " + " | ".join(cells) + " |")
    lines += ["", f"Expert J = {expert:.1f}, random J = {rand:.1f}." if expert is not None and rand is not None else ""]
    lines += [f"Wall time: " + ", ".join(f"{a} {t:.0f} s" for a, t in times.items()) + "."]
    for algo, note in notes.items():
        lines.append(f"{algo} failed: {note}")
    lines += ["", f"![online imitation]({png.name})"]
    return "\n".join(lines)


