"""Pictures of interactive imitation: the forest, DAgger against DAeQuIL.

- ``forest_figure(policies, out)``: Figure 4 of the paper: the forest with the demonstrator's
  paths, a DAgger rollout and a DAeQuIL rollout, side by side.
- ``forest_figure_from_store(store_dir, out)``: the same from a ``moma reproduce forest`` store
  (the final policy of each algorithm's run of one seed).
"""

from __future__ import annotations

import json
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
