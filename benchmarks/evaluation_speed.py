"""Evaluation cost: 10 episodes on batched env copies against the same 10 episodes one copy at a time.

Both runs play the same seeded episodes (so the returns must agree); the ratio is measured side by
side in one process. Usage: python benchmarks/evaluation_speed.py [--env ENV] [--episodes N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="CartPole-v1", help="environment with a paper expert (default CartPole-v1)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats; the best time of each is kept")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from moma.evaluation import evaluate
    from moma.experts import load_expert

    expert = load_expert("paper", args.env)
    times = {1: [], args.episodes: []}
    results = {}
    for _ in range(args.repeats):
        for n_envs in times:
            start = time.perf_counter()
            results[n_envs] = evaluate(expert, args.env, n_episodes=args.episodes, n_envs=n_envs)
            times[n_envs].append(time.perf_counter() - start)
    assert np.allclose(results[1].returns, results[args.episodes].returns), "batched and one-at-a-time episodes differ"
    one, many = min(times[1]), min(times[args.episodes])
    print(f"{args.env}, {args.episodes} episodes, J = {results[1].mean:.1f}")
    print(f"one copy at a time : {one:.2f} s")
    print(f"{args.episodes} copies batched : {many:.2f} s")
    print(f"ratio              : {one / many:.2f}x faster batched")


if __name__ == "__main__":
    main()
