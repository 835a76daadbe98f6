"""Speed reference: the `imitation` library's behavioural cloning (imitation.algorithms.bc.BC).

Runs in its own virtual environment, outside the repository, and does not import moma:

    python3 -m venv /work/venvs/imitation
    /work/venvs/imitation/bin/pip install torch==2.13.0
    /work/venvs/imitation/bin/pip install imitation torch==2.13.0
    /work/venvs/imitation/bin/python benchmarks/imitation_bc.py [--seconds 5] [--threads 1]

(that resolved to imitation 1.0.1, stable-baselines3 2.2.1, gymnasium 0.29.1, torch 2.13.0+cpu).

Data shaped like HalfCheetahBulletEnv-v0 with 5 demonstrations: obs Box(26,) float32, actions
Box(-1, 1, (6,)) float32, 5000 transitions of seeded random values as `types.Transitions`; the
speed does not depend on the values. BC with imitation's defaults (batch 32, Adam, ent_weight
1e-3), timed over `bc.train(n_batches=N)` after a warm-up call, N chosen from a short
calibration so one measurement lasts about --seconds. Two policies:
  - default: imitation's FeedForward32Policy (SB3 ActorCriticPolicy, net_arch [32, 32], Tanh);
  - mlp256: SB3 ActorCriticPolicy with net_arch [256, 256], ReLU (moma's BC hidden sizes).
Both are SB3 actor-critic policies: BC's loss calls evaluate_actions, which also runs the value
network (pi and vf each [32, 32] / [256, 256]) and a Gaussian log-likelihood + entropy.
The logger has no output formats (imitation's default one prints a table to stdout and writes
files under /tmp); it is called once per train() call, so it does not weigh on the timing.
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import gymnasium as gym
import imitation
import numpy as np
import torch
from imitation.algorithms import bc
from imitation.data import types
from imitation.util import logger as imit_logger
from stable_baselines3.common.policies import ActorCriticPolicy


def transitions(n=5000, seed=0) -> types.Transitions:
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((n + 1, 26)).astype(np.float32)
    dones = np.zeros(n, dtype=bool)
    dones[999::1000] = True
    return types.Transitions(obs=obs[:-1], acts=rng.uniform(-1, 1, (n, 6)).astype(np.float32),
                             infos=np.array([{}] * n), next_obs=obs[1:], dones=dones)


def steps_per_s(policy_kind: str, data, seconds: float, log_dir: str) -> float:
    obs_space = gym.spaces.Box(-np.inf, np.inf, (26,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    policy = None
    if policy_kind == "mlp256":
        policy = ActorCriticPolicy(obs_space, act_space, lr_schedule=lambda _: torch.finfo(torch.float32).max,
                                   net_arch=[256, 256], activation_fn=torch.nn.ReLU)
    trainer = bc.BC(observation_space=obs_space, action_space=act_space, rng=np.random.default_rng(0),
                    policy=policy, demonstrations=data, batch_size=32,
                    custom_logger=imit_logger.configure(log_dir, format_strs=[]))

    def timed(n: int) -> float:
        t0 = time.perf_counter()
        trainer.train(n_batches=n, progress_bar=False, log_interval=10**9)
        return time.perf_counter() - t0

    timed(20)  # warm-up
    n_cal = 200
    n = max(n_cal, int(seconds * n_cal / timed(n_cal)))
    return n / timed(n)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=5.0, help="approximate duration of one measurement")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    data = transitions()
    with tempfile.TemporaryDirectory() as log_dir:
        default = steps_per_s("default", data, args.seconds, log_dir)
        mlp256 = steps_per_s("mlp256", data, args.seconds, log_dir)
    print(json.dumps({"imitation_version": imitation.__version__, "torch_version": torch.__version__,
                      "threads": torch.get_num_threads(), "default_policy_steps_per_s": round(default, 1),
                      "mlp256_steps_per_s": round(mlp256, 1), "batch_size": 32}))


if __name__ == "__main__":
    main()
