"""Learner speed per device, side by side in one run: updates/s of the offline learners (BC at its
batch of 32, AdVIL at its batch of 1024, on HalfCheetah-shaped data) and environment steps/s of
the SAC-based online learners (SQIL, AdRIL on Pendulum-v1, updates included), on every device
present (the CPU, and CUDA when torch sees it).

    python benchmarks/device_speed.py [--seconds 10] [--threads 1] [--devices cpu cuda]

Each figure is one learner's ``learn`` called in chunks for about ``--seconds`` after a warm-up
(the online learners' warm-up covers SB3's ``learning_starts``), through the public API with
``device=``, so it includes what a user's run pays: minibatch draws on the CPU handed to the
device, SB3's rollouts and transfers. It prints the CPU model (/proc/cpuinfo) and the GPU's name.
Random data of the right shapes: the speed does not depend on the values.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        if names:
            return f"{names[0]} ({len(names)} logical CPUs)"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def devices_present() -> list[str]:
    return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def halfcheetah_demos(n_trajectories: int = 5, length: int = 1000, seed: int = 0):
    from moma.data import Dataset, Trajectory

    rng = np.random.default_rng(seed)
    trajs = [Trajectory(obs=rng.standard_normal((length + 1, 26)).astype(np.float32),
                        acts=rng.uniform(-1, 1, (length, 6)).astype(np.float32), truncated=True)
             for _ in range(n_trajectories)]
    return Dataset(trajs, env_id="HalfCheetahBulletEnv-v0")


def pendulum_demos(n_trajectories: int = 4, seed: int = 0):
    import moma

    return moma.collect_demos(lambda o: np.clip(-2.0 * o[:, :1], -2.0, 2.0), "Pendulum-v1", n_trajectories=n_trajectories, seed=seed)


def timed(learner, chunk: int, seconds: float, warmup: int) -> float:
    """Steps per second of ``learner.learn(chunk)`` repeated for about ``seconds``, after ``warmup`` steps."""
    if warmup:
        learner.learn(warmup)
    if learner.device.type == "cuda":
        torch.cuda.synchronize()
    done, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        learner.learn(chunk)
        done += chunk
    if learner.device.type == "cuda":
        torch.cuda.synchronize()
    return done / (time.perf_counter() - t0)


def offline_rate(name: str, device: str, seconds: float) -> float:
    import moma

    cls = getattr(moma, name)
    cfg = cls.config_for("HalfCheetahBulletEnv-v0", steps=10**9, log_every=100, progress=False)
    learner = cls("HalfCheetahBulletEnv-v0", demos=halfcheetah_demos(), config=cfg, seed=0, device=device)
    return timed(learner, 100, seconds, warmup=100)


def online_rate(name: str, device: str, seconds: float, demos) -> float:
    import moma

    cls = getattr(moma, name)
    cfg = cls.config_for("Pendulum-v1", steps=10**9, eval_every=10**9, learning_starts=256)
    learner = cls("Pendulum-v1", demos=demos, config=cfg, seed=0, device=device)
    return timed(learner, 256, seconds, warmup=512)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring time per learner and device (default 10)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1, moma's default)")
    parser.add_argument("--devices", nargs="+", default=None, help="devices to measure (default: every one present)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    devices = args.devices or devices_present()
    print(f"CPU: {cpu_model()}; torch {torch.__version__}, {args.threads} thread(s)")
    if torch.cuda.is_available():
        print(f"GPU: {torch.cuda.get_device_name(0)} (CUDA {torch.version.cuda})")
    else:
        print("GPU: none (torch sees no CUDA device)")
    demos = pendulum_demos()
    rows = [("BC", "updates/s", lambda d: offline_rate("BC", d, args.seconds)),
            ("AdVIL", "updates/s", lambda d: offline_rate("AdVIL", d, args.seconds)),
            ("SQIL", "env steps/s", lambda d: online_rate("SQIL", d, args.seconds, demos)),
            ("AdRIL", "env steps/s", lambda d: online_rate("AdRIL", d, args.seconds, demos))]
    print(f"\n{'learner':<8} {'unit':<12} " + " ".join(f"{d:>10}" for d in devices))
    for name, unit, measure in rows:
        figures = [measure(d) for d in devices]
        print(f"{name:<8} {unit:<12} " + " ".join(f"{f:>10.1f}" for f in figures), flush=True)


if __name__ == "__main__":
    main()
