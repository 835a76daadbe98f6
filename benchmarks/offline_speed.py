"""Updates per second of the offline learners, against a plain eager reference loop measured
in the same run (same machine, same moment, same threads).

    python benchmarks/offline_speed.py [--threads 2] [--seconds 20] [--imitation-python PY]

AdVIL at batch 1024 on HalfCheetah-shaped data (obs 26, act 6, 5000 pairs: 5 trajectories),
moma with 1 network and with 5 stacked seeds, and the reference: a careful eager loop over
nn.Modules (one policy step, one critic step with autograd's double-backward gradient penalty,
Adam, clipping). BC at batch 32, moma and an eager loop, and, with ``--imitation-python`` (or
$MOMA_IMITATION_PYTHON), the `imitation` library's BC run by benchmarks/imitation_bc.py in its own
virtual environment (its docstring says how to make it), between the moma measurements. Random
data of the right shapes: the speed does not depend on the values.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn


def halfcheetah_like(n_trajectories=5, length=1000, seed=0):
    from moma.algorithms import offline as O
    from moma.data import Dataset, Trajectory

    rng = np.random.default_rng(seed)
    trajs = [Trajectory(obs=rng.standard_normal((length, 26)).astype(np.float32),
                        acts=rng.uniform(-1, 1, (length, 6)).astype(np.float32), truncated=True)
             for _ in range(n_trajectories)]
    return O.prepare_data(Dataset(trajs, env_id="HalfCheetahBulletEnv-v0"), "HalfCheetahBulletEnv-v0")


def rate(step_fn, seconds: float, warmup: int = 3) -> float:
    for _ in range(warmup):
        step_fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step_fn()
        n += 1
    return n / (time.perf_counter() - t0)


def moma_rate(module, cfg, data, seeds, seconds):
    learner = module.STACK(cfg, data, seeds)
    state = {"batches": learner.draw_chunk(100), "t": 0, "step": 0}

    def step():
        if state["t"] == 100:
            state["batches"], state["t"] = learner.draw_chunk(100), 0
        t = state["t"]
        metrics = learner.update(state["step"] + 1000, {k: v[t] for k, v in state["batches"].items()})
        state["t"] += 1
        state["step"] += 1
        return metrics

    return rate(step, seconds)


def matmul_gflops(seconds: float) -> float:
    """This machine's float32 matrix-multiply rate at AdVIL's shapes (1024 x 256 by 256 x 256)."""
    a, b = torch.randn(1024, 256), torch.randn(256, 256)
    return 2 * 1024 * 256 * 256 * rate(lambda: a @ b, seconds) / 1e9


def advil_gflop_per_update(batch=1024, obs=26, act=6, hidden=256) -> float:
    """FLOPs of one AdVIL update (moma's, 256x256 networks), counted layer by layer: per sample,
    the policy step is pi forward and backward (3P) and f forward plus its input gradient (2F),
    the critic step pi forward (P), f forward and backward on the expert and learner points (2 x 3F)
    and the gradient penalty (masks, the input gradient and its backward: 4F), less the first-layer
    input gradients autograd skips; plus the orthogonal regulariser on pi's weights (W^T W, forward
    and backward), whatever the batch. P, F: multiply-adds of one sample through pi, f. Equal to
    torch's FlopCounterMode on one update (2.477 GFLOP)."""
    P = obs * hidden + hidden * hidden + hidden * act
    F = (obs + act) * hidden + hidden * hidden + hidden
    per_sample = 4 * P + 12 * F - obs * hidden - 2 * (obs + act) * hidden - 4 * hidden
    ortho = 3 * (obs * obs * hidden + hidden**3 + hidden * hidden * act)
    return 2 * (batch * per_sample + ortho) / 1e9


def eager_advil(data, batch, seconds):
    """A plain, careful eager AdVIL loop (what one would write with nn.Modules)."""
    torch.manual_seed(0)
    obs, acts = data.obs, data.acts
    pi = nn.Sequential(nn.Linear(26, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 6))
    f = nn.Sequential(nn.Linear(32, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1))
    opt_pi = torch.optim.Adam(pi.parameters(), lr=8e-6, foreach=True)
    opt_f = torch.optim.Adam(f.parameters(), lr=8e-4, foreach=True)

    def step():
        idx = torch.randint(len(obs), (batch,))
        s, a = obs[idx], acts[idx]
        pa = pi(s)
        ortho = sum(((w.t() @ w) * (1 - torch.eye(w.shape[1]))).pow(2).sum() for n_, w in pi.named_parameters() if "weight" in n_)
        pi_loss = f(torch.cat([s, pa], 1)).mean() + 0.2 * (pa - a).pow(2).mean() + 1e-4 * ortho
        opt_pi.zero_grad(set_to_none=True)
        pi_loss.backward()
        nn.utils.clip_grad_norm_(pi.parameters(), 40.0)
        opt_pi.step()
        with torch.no_grad():
            pa = pi(s)
        learner, expert = torch.cat([s, pa], 1), torch.cat([s, a], 1)
        eps = torch.rand(batch, 1)
        inter = (eps * expert + (1 - eps) * learner).requires_grad_(True)
        (g,) = torch.autograd.grad(f(inter).sum(), inter, create_graph=True)
        gp = ((g.pow(2).sum(1) + 1e-12).sqrt() - 0.4).pow(2).mean()
        f_loss = f(expert).mean() - f(learner).mean() + 10 * gp
        opt_f.zero_grad(set_to_none=True)
        f_loss.backward()
        nn.utils.clip_grad_norm_(f.parameters(), 40.0)
        opt_f.step()

    return rate(step, seconds)


def eager_bc(data, batch, seconds):
    torch.manual_seed(0)
    obs, acts = data.obs, data.acts
    pi = nn.Sequential(nn.Linear(26, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 6))
    opt = torch.optim.Adam(pi.parameters(), lr=1e-3, foreach=True)

    def step():
        idx = torch.randint(len(obs), (batch,))
        loss = (pi(obs[idx]) - acts[idx]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return rate(step, seconds)


def imitation_bc(python: str, seconds: float, threads: int) -> dict:
    """imitation's BC steps/s, from benchmarks/imitation_bc.py run by ``python`` (its own venv)."""
    script = Path(__file__).with_name("imitation_bc.py")
    out = subprocess.run([python, str(script), "--seconds", str(seconds), "--threads", str(threads)],
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{script.name} failed under {python}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=2, help="torch threads (the paper's numbers: this 2-core machine)")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds per measurement")
    p.add_argument("--stack", type=int, default=5, help="seeds stacked")
    p.add_argument("--imitation-python", default=os.environ.get("MOMA_IMITATION_PYTHON"),
                   help="python of a venv with `imitation` installed (see benchmarks/imitation_bc.py)")
    p.add_argument("--only", choices=["advil", "bc"], default=None, help="measure one learner only")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    from moma.algorithms import advil, bc

    data = halfcheetah_like()
    cfg_a = advil.Config(progress=False)
    cfg_b = bc.Config(progress=False)
    print(f"torch {torch.__version__}, {args.threads} threads, {args.seconds:.0f} s per measurement")
    if args.only in (None, "advil"):
        ref = eager_advil(data, 1024, args.seconds)
        one = moma_rate(advil, cfg_a, data, [0], args.seconds)
        many = moma_rate(advil, cfg_a, data, list(range(args.stack)), args.seconds)
        peak = matmul_gflops(min(args.seconds, 5.0))
        ceiling = peak / advil_gflop_per_update()
        print(f"AdVIL batch 1024   arithmetic ceiling: {ceiling:6.1f} updates/s ({advil_gflop_per_update():.2f} GFLOP "
              f"per update at this machine's {peak:.0f} GFLOP/s of 1024x256x256 matmul)")
        print(f"AdVIL batch 1024   eager reference: {ref:6.1f} updates/s")
        print(f"AdVIL batch 1024   moma, 1 seed:    {one:6.1f} updates/s  ({one / ref:.2f}x the reference, "
              f"{one / ceiling:.0%} of the ceiling)")
        print(f"AdVIL batch 1024   moma, {args.stack} seeds:   {many:6.1f} stacked updates/s = {many * args.stack:6.1f} seed-updates/s "
              f"({many * args.stack / one:.2f}x one seed's throughput)")
    if args.only in (None, "bc"):
        ref_b = eager_bc(data, 32, args.seconds)
        one_b = moma_rate(bc, cfg_b, data, [0], args.seconds)
        imit = imitation_bc(args.imitation_python, args.seconds, args.threads) if args.imitation_python else None
        one_b2 = moma_rate(bc, cfg_b, data, [0], args.seconds)  # again after imitation: the load may drift
        many_b = moma_rate(bc, cfg_b, data, list(range(args.stack)), args.seconds)
        moma_b = (one_b + one_b2) / 2
        print(f"BC batch 32        eager reference: {ref_b:6.0f} steps/s")
        print(f"BC batch 32        moma, 1 seed:    {moma_b:6.0f} steps/s  ({moma_b / ref_b:.2f}x the reference; "
              f"measured before and after imitation: {one_b:.0f}, {one_b2:.0f})")
        if imit is not None:
            d, m = imit["default_policy_steps_per_s"], imit["mlp256_steps_per_s"]
            print(f"BC batch 32        imitation {imit['imitation_version']} BC, default policy (32x32): {d:6.0f} steps/s "
                  f"(moma {moma_b / d:.2f}x)")
            print(f"BC batch 32        imitation {imit['imitation_version']} BC, 256x256 policy:         {m:6.0f} steps/s "
                  f"(moma {moma_b / m:.2f}x)")
        else:
            print("BC batch 32        imitation: not measured (give --imitation-python, see benchmarks/imitation_bc.py)")
        print(f"BC batch 32        moma, {args.stack} seeds:   {many_b:6.0f} stacked steps/s = {many_b * args.stack:6.0f} seed-steps/s "
              f"({many_b * args.stack / moma_b:.2f}x one seed's throughput)")


if __name__ == "__main__":
    main()
