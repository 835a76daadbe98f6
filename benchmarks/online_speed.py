"""AdRIL's overhead against plain SB3 SAC, measured side by side in one run.

The issue's target: AdRIL's reward recomputation and sampling add at most 10% to plain SAC's time
per environment step. Both learners use Table 10's settings (train_freq 64, gradient_steps 64,
batch 256, 256 x 256) on the same env; both buffers are pre-filled with ``--buffer-rows`` learner
rows (AdRIL's also holds ``--expert-rows`` expert rows and relabels all of them every 1250 steps),
so that recomputation runs at a realistic buffer size. The two learners alternate in chunks of
``--chunk`` env steps (so a load change on a shared machine hits both), and the script prints the
median time per env step of each and their ratio, plus micro-timings of one relabel and one
sample against SB3's ``ReplayBuffer.sample``.

    python benchmarks/online_speed.py                       # Pendulum-v1, quick
    python benchmarks/online_speed.py --env HalfCheetahBulletEnv-v0 --chunk 2048 --chunks 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def prefill(buffer, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    n = min(n, buffer.buffer_size - 1)
    shape = buffer.observations[:n].shape
    buffer.observations[:n] = rng.standard_normal(shape).astype(buffer.observations.dtype)
    buffer.next_observations[:n] = rng.standard_normal(shape).astype(buffer.observations.dtype)
    buffer.actions[:n] = rng.uniform(-1, 1, buffer.actions[:n].shape)
    buffer.pos = n
    if hasattr(buffer, "rounds"):
        # n rows spread over the rounds that would have produced them
        buffer.rounds[:n] = (np.arange(n) // 1250).reshape(-1, 1)
        buffer.n_steps_added = n
        buffer.current_round = n // 1250
        buffer.relabel()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="Pendulum-v1", help="environment id (default Pendulum-v1)")
    p.add_argument("--chunk", type=int, default=640, help="env steps per timed chunk (default 640)")
    p.add_argument("--chunks", type=int, default=3, help="chunks per learner (default 3)")
    p.add_argument("--buffer-rows", type=int, default=200_000, help="learner rows pre-filled in both buffers (default 200k)")
    p.add_argument("--expert-rows", type=int, default=4_995, help="expert rows in AdRIL's buffer (default 4995: 5 of the paper's HalfCheetah trajectories)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    from stable_baselines3 import SAC

    from moma.algorithms import adril
    from moma.algorithms.replay import ExpertRows
    from moma.algorithms.sb3_glue import make_offpolicy_learner, make_sb3_vec_env

    cfg = adril.Config(learning_starts=0)
    env = make_sb3_vec_env(args.env)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    rng = np.random.default_rng(1)
    n_e = args.expert_rows
    expert = ExpertRows(rng.standard_normal((n_e, obs_dim)).astype(np.float32), rng.uniform(-1, 1, (n_e, act_dim)).astype(np.float32),
                        rng.standard_normal((n_e, obs_dim)).astype(np.float32), np.zeros(n_e, np.float32))
    plain = SAC("MlpPolicy", env, learning_rate=7.3e-4, buffer_size=cfg.buffer_size, learning_starts=0, batch_size=cfg.batch_size,
                tau=cfg.tau, gamma=cfg.gamma, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
                policy_kwargs=dict(net_arch=list(cfg.hidden)), seed=0, device="cpu", verbose=0)
    ours = make_offpolicy_learner(args.env, cfg, 0, expert, adril.labels_for(cfg), round_length=cfg.f_update_every)
    prefill(plain.replay_buffer, args.buffer_rows)
    prefill(ours.replay_buffer, args.buffer_rows)

    times = {"sac": [], "adril": []}
    for _ in range(args.chunks):
        for name, model in (("sac", plain), ("adril", ours)):
            t = time.perf_counter()
            model.learn(args.chunk, reset_num_timesteps=False)
            times[name].append((time.perf_counter() - t) / args.chunk)

    # micro-timings at this buffer size
    buf, ref = ours.replay_buffer, plain.replay_buffer
    t = time.perf_counter()
    for _ in range(5):
        buf.relabel()
    relabel = (time.perf_counter() - t) / 5
    def per_call(fn, n=200):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        return (time.perf_counter() - t) / n
    sample_ours = per_call(lambda: buf.sample(cfg.batch_size))
    sample_sb3 = per_call(lambda: ref.sample(cfg.batch_size))

    sac, ad = statistics.median(times["sac"]), statistics.median(times["adril"])
    print(f"env {args.env}, Table 10 settings, buffers pre-filled with {buf.n_learner:,} learner rows (+{n_e:,} expert rows for AdRIL), "
          f"{args.chunks} alternating chunks of {args.chunk} env steps, torch threads {args.threads}")
    print(f"  plain SB3 SAC : {1e3 * sac:8.2f} ms per env step (chunks: {', '.join(f'{1e3 * x:.2f}' for x in times['sac'])})")
    print(f"  AdRIL         : {1e3 * ad:8.2f} ms per env step (chunks: {', '.join(f'{1e3 * x:.2f}' for x in times['adril'])})")
    print(f"  ratio         : {ad / sac:8.3f}  (target <= 1.10)")
    print(f"  one relabel of {buf.n_learner + n_e:,} rows: {1e3 * relabel:.2f} ms = {1e3 * relabel / cfg.f_update_every:.4f} ms per env step (every {cfg.f_update_every} steps)")
    print(f"  sample({cfg.batch_size}): ours {1e3 * sample_ours:.3f} ms, SB3's ReplayBuffer {1e3 * sample_sb3:.3f} ms "
          f"(one sample per gradient step, {cfg.gradient_steps / cfg.train_freq:g} per env step)")
    overhead = relabel / cfg.f_update_every + (sample_ours - sample_sb3) * cfg.gradient_steps / cfg.train_freq
    print(f"  overhead from the micro-timings: {1e3 * overhead:.4f} ms per env step = {100 * overhead / sac:.2f}% of plain SAC's step")


if __name__ == "__main__":
    main()
