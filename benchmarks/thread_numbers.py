"""Does a fixed seed give the same numbers at 1 and at 2 torch threads? (issue 19)

    python benchmarks/thread_numbers.py [--families bc,advil,sqil,adril]

Each family trains briefly from seed 0 in a fresh process per thread count (BC: 2000 updates,
AdVIL: 200, on HalfCheetah-shaped random data; SQIL and AdRIL: 1500 environment steps of
Pendulum-v1 on random demonstrations) and prints a digest of its learned weights, at 1 thread
and twice at 2 (a fixed count gives the same numbers run after run). Where 1 and 2 differ, the
run's numbers depend on its thread count: that is why moma fixes the count for a
whole run (``moma.threads``, recorded in the run's ``config.json``) instead of adapting it to the
machine's load as the run goes, which would make a seed's numbers depend on what else was running.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
from pathlib import Path

FAMILIES = ("bc", "advil", "sqil", "adril")


def digest(state) -> str:
    import torch

    h = hashlib.sha256()

    def walk(x):
        if isinstance(x, torch.Tensor):
            h.update(x.detach().cpu().contiguous().numpy().tobytes())
        elif isinstance(x, dict):
            for k in sorted(x, key=str):
                walk(x[k])
        elif isinstance(x, (list, tuple)):
            for v in x:
                walk(v)

    walk(state)
    return h.hexdigest()[:16]


def train(family: str) -> str:
    """The weights' digest after a short fixed-seed run of ``family`` (in this process)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import moma

    if family in ("bc", "advil"):
        import numpy as np

        from moma.data import Dataset, Trajectory

        rng = np.random.default_rng(0)
        trajs = [Trajectory(obs=rng.standard_normal((1000, 26)).astype(np.float32),
                            acts=rng.uniform(-1, 1, (1000, 6)).astype(np.float32), truncated=True) for _ in range(5)]
        demos = Dataset(trajs, env_id="HalfCheetahBulletEnv-v0")
        cls, n = (moma.BC, 2000) if family == "bc" else (moma.AdVIL, 200)
        learner = cls("HalfCheetahBulletEnv-v0", demos=demos, config=cls.Config(progress=False), seed=0).learn(n)
        return digest(learner.state_dict())
    from threads import pendulum_demos

    cls = moma.SQIL if family == "sqil" else moma.AdRIL
    learner = cls("Pendulum-v1", demos=pendulum_demos(), config=cls.Config(buffer_size=100_000), seed=0).learn(1500)
    return digest(learner.policy.state_dict())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--worker", nargs=2, metavar=("FAMILY", "THREADS"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        from moma.threads import configure_threads

        configure_threads(int(args.worker[1]))
        print(train(args.worker[0]))
        return
    print("family   1 thread          2 threads         2 threads again   1 and 2 agree  2 and 2 agree")
    for family in args.families.split(","):
        out = [subprocess.run([sys.executable, __file__, "--worker", family, str(n)], capture_output=True, text=True,
                              check=True).stdout.split()[-1] for n in (1, 2, 2)]
        print(f"{family:<8} {out[0]:<17} {out[1]:<17} {out[2]:<17} {'yes' if out[0] == out[1] else 'no':<14} "
              f"{'yes' if out[1] == out[2] else 'no'}", flush=True)


if __name__ == "__main__":
    main()
