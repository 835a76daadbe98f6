"""Evaluate the final policy of every complete run in a store on more episodes than the protocol's.

    python benchmarks/more_episodes.py STORE [STORE ...] [--env ENV] [--episodes 50] [--seed 2000000]

For each run of STORE/runs/*/ with a policy.zip (only those on --env when given), evaluates it
deterministically on --episodes episodes from evaluation seed --seed (apart from the protocol's,
which start at 1,000,000) and prints the mean ± s.e., and how many episodes fall under 0, in
[0, 1000), in [1000, 1800), at 1800 or more, and under half the expert's return ("stuck").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("stores", type=Path, nargs="+")
    p.add_argument("--env", default=None, help="only the runs on this environment")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=2_000_000)
    args = p.parse_args()
    torch.set_num_threads(1)
    import json

    import moma
    from moma.envs import env_info

    for store in args.stores:
        for run in sorted((store / "runs").glob("*/")):
            if not (run / "policy.zip").exists():
                continue
            env = json.loads((run / "spec.json").read_text())["env"]
            if args.env and env != args.env:
                continue
            result = moma.evaluate(moma.load_policy(run / "policy.zip"), env, n_episodes=args.episodes, seed=args.seed)
            r = np.asarray(result.returns)
            info = env_info(env)
            stuck = int((r < info.expert_return / 2).sum()) if info and info.expert_return else None
            bins = [int((r < 0).sum()), int(((r >= 0) & (r < 1000)).sum()), int(((r >= 1000) & (r < 1800)).sum()), int((r >= 1800).sum())]
            print(f"{run.name}: {r.mean():.1f} ± {r.std(ddof=1) / np.sqrt(len(r)):.1f} over {len(r)}; "
                  f"under 0 / 0-1000 / 1000-1800 / 1800+: {' / '.join(map(str, bins))}; stuck: {stuck}; "
                  f"median {np.median(r):.0f}", flush=True)


if __name__ == "__main__":
    main()
