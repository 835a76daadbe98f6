"""What the finiteness check costs the offline learners: its time per point against the time of
the chunk of updates it follows, measured side by side in one run.

    python benchmarks/finite_check_cost.py [--algo bc] [--chunks 6] [--threads 1]

The learner trains on random Pendulum-shaped data (obs 3, act 1; the paper's networks for each
algorithm) with ``log_every`` at its default (500 updates a point). Reported: the mean time of
a chunk of updates, the mean time of ``check_finite`` on that learner's metrics and weights
(repeated 200 times), and their ratio, which is the check's overhead.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="bc", choices=("bc", "advil", "valuedice"))
    parser.add_argument("--chunks", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (more than the free cores slows both sides alike)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)

    from moma.algorithms import get_learner
    from moma.data import Dataset, Trajectory
    from moma.training.finite import check_finite

    rng = np.random.default_rng(0)
    demos = Dataset([Trajectory(obs=rng.normal(size=(201, 3)).astype(np.float32), acts=rng.uniform(-2, 2, (200, 1)), truncated=True)
                     for _ in range(5)], env_id="Pendulum-v1")
    cls = get_learner(args.algo)
    learner = cls("Pendulum-v1", demos=demos, config=cls.config_for("Pendulum-v1", progress=False), seed=0)
    chunk = learner.config.log_every
    learner.learn(chunk)  # warm up
    t0 = time.perf_counter()
    learner.learn(chunk * args.chunks)
    per_chunk = (time.perf_counter() - t0) / args.chunks
    metrics = dict(learner.last_metrics)
    t0 = time.perf_counter()
    for _ in range(200):
        check_finite(learner.name, "here", metrics, learner.core.named_parameters())
    per_check = (time.perf_counter() - t0) / 200
    print(f"{args.algo}: {chunk} updates {per_chunk * 1e3:.1f} ms, check {per_check * 1e6:.0f} us, "
          f"overhead {100 * per_check / per_chunk:.3f}%")


if __name__ == "__main__":
    main()
