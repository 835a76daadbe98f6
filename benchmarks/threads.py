"""Update speed of each learner family with 1 and 2 torch threads, on an idle machine and beside
one competing busy process, measured in the same run: what moma's thread default
(``moma.threads``) is chosen from (issue 19).

    python benchmarks/threads.py [--seconds 3] [--chunks 3] [--families bc,advil,sqil,adril,dagger] [--json out.json]

Settings: ``1`` and ``2`` (threads, torch loaded before moma sets anything: OpenMP's own wait,
whose idle threads spin a while before they sleep; moma before issue 19), ``2p`` (two threads
after ``moma.threads.configure_threads()``, which asks for ``OMP_WAIT_POLICY=PASSIVE``: idle
threads sleep) and ``default`` (``configure_threads()`` with no $MOMA_THREADS). A subprocess per
wait policy, because OpenMP reads it once, when torch loads; the thread counts of one process
alternate in chunks. Loads: ``idle`` (nothing of this script's but the worker) and ``busy`` (one
Python busy loop this script starts, not pinned, standing in for a second run or a test suite).
``pair``: two ``default`` (then two ``2p``) processes measuring the same seconds, each against
``1`` alone. Every load also says how many cores other processes used meanwhile; where they used
more than ``--max-other`` the line is flagged (and, with ``--tries``, measured again): a test
suite or a training run left running makes "idle" busy. Ratios of 1 to 2 threads within one
process are the robust numbers on a shared machine: their chunks alternate under the same load.

Families and their units: bc (BC batch 32, updates/s), advil (AdVIL batch 1024, updates/s), sqil
and adril (SAC on Pendulum-v1, Table 9/10's train_freq 64 and gradient_steps 64, env steps/s),
dagger (DAgger on CartPole-v1, 64 x 64, gradient steps/s of a round: rollouts, labels and 500
steps). Random data of the right shapes; DAgger's expert is a fixed linear controller.

A subprocess builds its learner, says ``ready``, waits for ``go`` on stdin (so that two of them,
or one and the busy loop, measure the same seconds), prints one JSON line and waits for ``exit``.

What it measured on a 2-core AMD EPYC, and the default chosen from it: the comment on
``moma.threads.DEFAULT_THREADS``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

FAMILIES = ("bc", "advil", "sqil", "adril", "dagger")
SETTINGS = ("1", "2", "2p", "default")  # the rows of the table
UNITS = {"bc": "updates/s", "advil": "updates/s", "sqil": "env steps/s", "adril": "env steps/s", "dagger": "grad steps/s"}


# ---------------------------------------------------------------------------------------------
# the measured work (in the subprocess)

def offline_step(family: str):
    """One update of BC (batch 32) or AdVIL (batch 1024) on HalfCheetah-shaped data, the stacked
    core of ``moma_rate`` in benchmarks/offline_speed.py with one seed."""
    sys.path.insert(0, str(Path(__file__).parent))
    from offline_speed import halfcheetah_like

    from moma.algorithms import advil, bc

    module = advil if family == "advil" else bc
    learner = module.STACK(module.Config(progress=False), halfcheetah_like(), [0])
    state = {"batches": learner.draw_chunk(100), "t": 0, "step": 0}

    def step() -> int:
        if state["t"] == 100:
            state["batches"], state["t"] = learner.draw_chunk(100), 0
        t = state["t"]
        learner.update(state["step"] + 1000, {k: v[t] for k, v in state["batches"].items()})
        state["t"] += 1
        state["step"] += 1
        return 1

    return step


def pendulum_demos(n_trajectories: int = 5, length: int = 200, seed: int = 0):
    import numpy as np

    from moma.data import Dataset, Trajectory

    rng = np.random.default_rng(seed)
    theta = rng.uniform(-np.pi, np.pi, (n_trajectories, length + 1))
    trajs = [Trajectory(obs=np.stack([np.cos(t), np.sin(t), rng.uniform(-8, 8, length + 1)], 1).astype(np.float32),
                        acts=rng.uniform(-2, 2, (length, 1)).astype(np.float32), truncated=True) for t in theta]
    return Dataset(trajs, env_id="Pendulum-v1")


def online_step(family: str):
    """SQIL or AdRIL on Pendulum-v1: 64 env steps and 64 SAC updates of batch 256 per call."""
    import moma

    cls = moma.SQIL if family == "sqil" else moma.AdRIL
    # restart_every None: AdRIL's per-round restarts take learning_starts random steps without
    # updates, which would make the rate depend on where in a round the measurement falls
    config = cls.Config(buffer_size=100_000, learning_starts=64, restart_every=None, steps=10**7)
    learner = cls("Pendulum-v1", demos=pendulum_demos(), config=config, seed=0)
    learner.learn(128)  # past learning_starts: every later call updates

    def step() -> int:
        learner.learn(64)
        return 64

    return step


def dagger_step(family: str):
    """One DAgger round on CartPole-v1 after two warm-up rounds (so that every measured round
    rolls out a policy that balances: 2 x 500 env steps, 500 gradient steps)."""
    import numpy as np

    import moma

    def expert(obs):  # a linear controller that balances CartPole-v1 for its 500 steps
        obs = np.asarray(obs, dtype=np.float64).reshape(-1, 4)
        return (obs @ np.array([0.5, 1.0, 20.0, 3.0]) > 0).astype(np.int64)

    config = moma.DAgger.Config(rounds=10**6, trajs_per_round=2, updates_per_round=500, eval_episodes=1)
    learner = moma.DAgger("CartPole-v1", expert=expert, config=config, seed=0)
    learner.learn(3)

    def step() -> int:
        learner.learn(1)
        return config.steps

    return step


def worker(family: str, mode: str, counts: list[str], seconds: float, chunks: int) -> None:
    """Measure ``family`` with each thread count in ``counts`` ("default": moma's), in ``chunks``
    interleaved chunks of ``seconds / chunks`` (1, 2, 1, 2, ...: a load that drifts hits every
    count alike). mode "openmp": torch loads first, with OpenMP's own wait policy (moma before
    issue 19); "moma": ``configure_threads()`` runs first, as moma's entry points do."""
    from moma.threads import configure_threads, default_threads, thread_settings

    if mode == "moma":
        configure_threads()
    import torch

    numbers = [default_threads() if c == "default" else int(c) for c in counts]
    build = {"bc": offline_step, "advil": offline_step, "sqil": online_step, "adril": online_step, "dagger": dagger_step}[family]
    step = build(family)
    settings = thread_settings()
    for n in numbers:  # warm up each count (a first 2-thread region starts OpenMP's team)
        torch.set_num_threads(n)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 0.3:
            step()
    print("ready", flush=True)
    sys.stdin.readline()
    rates: dict[str, list[float]] = {c: [] for c in counts}
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(chunks):
        for c, n in zip(counts, numbers):
            torch.set_num_threads(n)
            done, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / chunks:
                done += step()
            rates[c].append(done / (time.perf_counter() - t0))
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    print(json.dumps({"family": family, "rates": rates, "settings": settings,
                      "cpu_s": cpu, "wall_s": wall}), flush=True)
    sys.stdin.readline()  # exit when told: the driver reads the machine's CPU time before this one's teardown


# ---------------------------------------------------------------------------------------------
# the driver

def worker_env() -> dict[str, str]:
    """This environment without any thread setting: the shell's must not decide what is measured."""
    drop = ("MOMA_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
    return {k: v for k, v in os.environ.items() if k not in drop}


class Worker:
    def __init__(self, family: str, mode: str, counts: list[str], seconds: float, chunks: int):
        self.family = family
        cmd = [sys.executable, __file__, "--worker", family, "--mode", mode, "--counts", ",".join(counts),
               "--seconds", str(seconds), "--chunks", str(chunks)]
        self.proc = subprocess.Popen(cmd, env=worker_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def wait_ready(self) -> None:
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            raise SystemExit(f"the {self.family} worker failed before it was ready (exit {self.proc.wait()})")

    def go(self) -> None:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()

    def result(self) -> dict:
        line = self.proc.stdout.readline()
        if not line.startswith("{"):
            raise SystemExit(f"the {self.family} worker failed (exit {self.proc.wait()})")
        return json.loads(line)

    def exit(self) -> None:
        self.proc.communicate("exit\n")


def machine_busy_seconds() -> float:
    """CPU seconds every process on this machine has used since boot (Linux's /proc/stat)."""
    with open("/proc/stat") as f:
        ticks = [int(x) for x in f.readline().split()[1:9]]  # user nice system idle iowait irq softirq steal
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")


def process_cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def together(workers: list[Worker], busy: BusyLoop | None = None) -> tuple[list[dict], float]:
    """Build every worker, then let them all measure the same seconds. Also returns the cores
    that other processes (not the workers, not the busy loop) used meanwhile: a test suite or a
    training run that was not paused makes an "idle" column busy, and this says so."""
    try:
        for w in workers:
            w.wait_ready()
        machine0, busy0, t0 = machine_busy_seconds(), busy.cpu_seconds() if busy else 0.0, time.perf_counter()
        for w in workers:
            w.go()
        results = [w.result() for w in workers]
        wall = time.perf_counter() - t0
        machine1, busy1 = machine_busy_seconds(), busy.cpu_seconds() if busy else 0.0
        for w in workers:
            w.exit()
    finally:  # an error or Ctrl-C leaves no worker behind
        for w in workers:
            if w.proc.poll() is None:
                w.proc.kill()
    ours = sum(r["cpu_s"] for r in results) + busy1 - busy0
    return results, max(0.0, (machine1 - machine0 - ours) / wall)


def clean(make: Callable[[], list[Worker]], busy: BusyLoop | None, max_other: float, tries: int) -> tuple[list[dict], float]:
    """``together`` again (up to ``tries`` times) while other processes use more than
    ``max_other`` cores: another engineer's test suite is not the load being measured."""
    for attempt in range(tries):
        results, other = together(make(), busy)
        if other <= max_other:
            break
        if attempt + 1 < tries:
            print(f"  ({results[0]['family']}: other processes used {other:.2f} cores; measuring again)", file=sys.stderr, flush=True)
    return results, other


class BusyLoop:
    """One competing busy process, not pinned: a Python loop that never sleeps."""

    def __enter__(self):
        self.proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()

    def cpu_seconds(self) -> float:
        return process_cpu_seconds(self.proc.pid)


def measure_family(family: str, seconds: float, chunks: int, max_other: float, tries: int) -> dict:
    """Rates of every setting under every load, {load: {setting: [chunk rates]}}; two processes
    at once, {"pair": {setting: [[chunk rates] per process]}}; and the cores other processes used
    meanwhile, {"other": {load: cores}}."""
    from moma.threads import WAIT_POLICY

    assert WAIT_POLICY == "PASSIVE", "the moma process's 2-thread count is the 2p setting"
    out: dict = {"other": {}, "pair": {}}
    for load in ("idle", "busy"):
        busy = BusyLoop() if load == "busy" else None
        with busy or contextlib.nullcontext():
            (before,), other_a = clean(lambda: [Worker(family, "openmp", ["1", "2"], seconds, chunks)], busy, max_other, tries)
            (moma,), other_b = clean(lambda: [Worker(family, "moma", ["default", "2"], seconds, chunks)], busy, max_other, tries)
        out[load] = {"1": before["rates"]["1"], "2": before["rates"]["2"], "2p": moma["rates"]["2"], "default": moma["rates"]["default"]}
        out["other"][load] = max(other_a, other_b)
    # two processes at once on an otherwise idle machine: moma's default, and 2 passive threads each
    for setting, count in (("default", "default"), ("2p", "2")):
        pair, out["other"][f"pair {setting}"] = clean(lambda: [Worker(family, "moma", [count], seconds, chunks) for _ in range(2)],
                                                      None, max_other, tries)
        out["pair"][setting] = [r["rates"][count] for r in pair]
    out["default_threads"] = moma["settings"]["threads"]
    return out


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    except FileNotFoundError:
        return "unknown (no lscpu)"
    names = [line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")]
    return names[0] if names else "unknown"


def spread(rates: list[float]) -> str:
    return f"{statistics.median(rates):8.1f} ({min(rates):.0f}-{max(rates):.0f})"


def report(results: dict[str, dict], seconds: float, chunks: int, max_other: float) -> None:
    from moma.threads import DEFAULT_THREADS, available_cores

    print(f"CPU: {cpu_model()}, {available_cores()} cores; {seconds:g} s per setting in {chunks} interleaved chunks; "
          f"moma's default: {DEFAULT_THREADS} thread(s)")
    print("rate: median of the chunks (min-max); vs best: the setting's median over the best setting's under that load")
    head = f"{'family':8} {'unit':13} {'setting':8} {'idle':>20} {'vs best':>8} {'busy':>20} {'vs best':>8}"
    print(head)
    print("-" * len(head))
    for family, r in results.items():
        best = {load: max(statistics.median(r[load][s]) for s in SETTINGS) for load in ("idle", "busy")}
        for s in SETTINGS:
            cells = [f"{spread(r[load][s]):>20} {statistics.median(r[load][s]) / best[load]:8.2f}" for load in ("idle", "busy")]
            print(f"{family:8} {UNITS[family]:13} {s:8} {cells[0]} {cells[1]}")
        alone = statistics.median(r["idle"]["1"])
        for setting, procs in r["pair"].items():
            pair = [statistics.median(v) for v in procs]
            print(f"{family:8} {'':13} two {setting} processes at once: {pair[0]:.1f} and {pair[1]:.1f} "
                  f"= {pair[0] / alone:.2f} and {pair[1] / alone:.2f} of setting 1 alone (idle)")
        other = r["other"]
        print(f"{family:8} {'':13} other processes used (cores): "
              + ", ".join(f"{k} {v:.2f}" for k, v in other.items()) + ("  <- not idle: rerun" if max(other.values()) > max_other else ""))
    print("settings: 1 and 2 threads with OpenMP's own wait (spin, then sleep); 2p: 2 threads, OMP_WAIT_POLICY=PASSIVE "
          "(configure_threads); default: configure_threads() with no MOMA_THREADS")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=3.0, help="seconds per setting and load (default 3)")
    p.add_argument("--chunks", type=int, default=3, help="interleaved chunks the seconds are cut into (default 3)")
    p.add_argument("--families", default=",".join(FAMILIES), help=f"comma-separated, of {', '.join(FAMILIES)}")
    p.add_argument("--max-other", type=float, default=0.25, help="flag (and with --tries, measure again) where other processes used more cores than this (default 0.25)")
    p.add_argument("--tries", type=int, default=1, help="measurements at most per setting while others keep the machine busy (default 1: flag, do not retry)")
    p.add_argument("--json", help="also write the chunk rates here")
    p.add_argument("--worker", choices=FAMILIES, help=argparse.SUPPRESS)
    p.add_argument("--counts", default="1,2", help=argparse.SUPPRESS)
    p.add_argument("--mode", choices=["openmp", "moma"], default="moma", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args.worker, args.mode, args.counts.split(","), args.seconds, args.chunks)
        return
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that the busy loop and the workers are ended
    families = [f for f in args.families.split(",") if f]
    unknown = set(families) - set(FAMILIES)
    if unknown:
        p.error(f"unknown families {sorted(unknown)}: choose from {', '.join(FAMILIES)}")
    results = {f: measure_family(f, args.seconds, args.chunks, args.max_other, args.tries) for f in families}
    report(results, args.seconds, args.chunks, args.max_other)
    if args.json:
        Path(args.json).write_text(json.dumps({"cpu": cpu_model(), "results": results}, indent=1))


if __name__ == "__main__":
    main()
