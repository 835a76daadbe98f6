"""Side by side, what separates two online runs (e.g. AdRIL seed 0, which reaches the expert, and
seed 1, which does not): per bin of environment steps, J, and the means of what SAC imitation runs
log once a round (the critic on expert and on learner rows, the entropy coefficient, the policy's
actions at the expert's states, the learner rows' rewards).

    python benchmarks/online_diagnose.py RUN_DIR_A RUN_DIR_B [--every 25000] [--probe]

A run folder is a store's ``runs/<run id>`` (it holds metrics.jsonl and evals.jsonl).
``--probe`` also rebuilds each SAC run's learner from its last checkpoint and rolls its
deterministic policy out for one evaluation episode: J, how much of the episode it stands still
(|forward speed| < 0.1), how far its states are from the nearest expert state (against the expert
states' own spacing), and the critic's value Q(s, pi(s)) on its states against the expert's.
It needs a checkpoint (a run stopped or still going: a finished run keeps its policy only), the
run's demonstrations at the path its spec.json names (relative paths from where the run was
started), and a SAC learner (SQIL, AdRIL); "still" reads the Bullet locomotion envs' speed.
One episode from one seed: a probe, not an evaluation.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

KEYS = ("train/q_expert", "train/q_learner", "train/ent_coef", "train/pi_action_abs", "train/pi_expert_mse",
        "train/reward_learner_mean", "train/critic_loss", "train/actor_loss")


def binned(run: Path, every: int) -> dict[int, dict[str, float]]:
    """Bin -> key -> mean over the metrics rows in that bin, plus J of the evaluation at its end."""
    from moma.logging import read_jsonl

    sums: dict[int, dict[str, list[float]]] = {}
    for row in read_jsonl(run / "metrics.jsonl"):
        b = int(row["step"]) // every
        for key in KEYS:
            value = row.get(key)
            if value is not None and math.isfinite(value):
                sums.setdefault(b, {}).setdefault(key, []).append(float(value))
    out = {b: {k: sum(v) / len(v) for k, v in d.items()} for b, d in sums.items()}
    for point in read_jsonl(run / "evals.jsonl"):
        b = int(point["step"]) // every - 1  # the evaluation at the end of bin b
        if b >= 0:
            out.setdefault(b, {})["J"] = float(point["mean"])
    return out


def probe(run: Path, seed: int = 1_000_000, steps: int = 1000) -> dict[str, float]:
    """The run's last checkpoint, its deterministic policy over one episode and its critic there."""
    import json

    import numpy as np
    import torch

    from moma.envs import make_env
    from moma.experiments.spec import RunSpec
    from moma.experiments.trainers import build_learner
    from moma.training.run import load_checkpoint_file

    spec = RunSpec(**json.loads((run / "spec.json").read_text()))
    learner = build_learner(spec)
    payload = load_checkpoint_file(run / "checkpoint.pt")
    if payload is None:
        raise SystemExit(f"{run}: no checkpoint.pt to probe (a finished run keeps its policy only)")
    learner.load_state_dict(payload["state"]["learner"])
    model = learner.model
    if not hasattr(model, "critic") or not hasattr(model.replay_buffer, "expert"):
        raise SystemExit(f"{run}: --probe reads a SAC critic and an imitation replay buffer (SQIL, AdRIL), not {spec.algorithm}'s")
    expert = model.replay_buffer.expert

    def q_pi(obs):
        with torch.no_grad():
            o = torch.as_tensor(np.asarray(obs, np.float32))
            return torch.min(torch.cat(model.critic(o, model.actor(o, deterministic=True)), 1), 1).values.numpy()

    env = make_env(spec.env)
    obs, _ = env.reset(seed=seed)
    states, ret = [], 0.0
    for _ in range(steps):
        states.append(obs)
        obs, r, term, trunc, _ = env.step(learner.policy.predict(obs[None], deterministic=True)[0][0])
        ret += float(r)
        if term or trunc:
            break
    S = np.asarray(states, np.float32)
    ref = expert.obs[:: max(1, len(expert.obs) // 2000)]
    def nearest(x, pool, skip_self=False):
        d = np.sqrt(((pool[None] - x[:, None]) ** 2).sum(-1))
        if skip_self:
            d[d == 0] = np.inf
        return np.median(d.min(1))
    # HalfCheetah and Ant: obs[3] is 0.3 x the forward speed (pybullet's locomotion envs)
    still = float((np.abs(S[:, 3] / 0.3) < 0.1).mean()) if S.shape[1] > 3 else float("nan")
    return {"step": float(learner.step), "J": ret, "still": still,
            "dist": float(nearest(S[::10], ref)), "expert_spacing": float(nearest(ref[::10], ref, True)),
            "q_policy": float(q_pi(S).mean()), "q_expert": float(q_pi(expert.obs[:2000]).mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs=2, type=Path)
    p.add_argument("--every", type=int, default=25_000, help="environment steps per bin")
    p.add_argument("--probe", action="store_true", help="roll out each run's checkpointed policy and probe its critic")
    args = p.parse_args(argv)
    for run in args.runs:
        if not (run / "metrics.jsonl").is_file():
            p.error(f"{run}: no metrics.jsonl (give a store's runs/<run id> folder)")
    a, b = (binned(run, args.every) for run in args.runs)
    cols = ("J", *KEYS)
    names = [c.split("/")[-1] for c in cols]
    print(f"A = {args.runs[0]}\nB = {args.runs[1]}")
    print("steps".rjust(9) + "".join(f"{n[:14]:>16}" for n in names))
    for k in sorted(a.keys() | b.keys()):
        for label, d in (("A", a), ("B", b)):
            row = d.get(k, {})
            cells = "".join(f"{row[c]:16.4g}" if c in row else f"{'':>16}" for c in cols)
            print(f"{(k + 1) * args.every:>7} {label}" + cells)
    if args.probe:
        print("\nprobe: one deterministic episode from each run's last checkpoint")
        print("run  env steps        J  still  dist to expert (spacing)  Q(s,pi) own states  on expert states")
        for label, run in zip("AB", args.runs):
            r = probe(run)
            print(f"{label:<4} {r['step']:>9.0f} {r['J']:>8.1f}  {r['still']:>5.2f}  {r['dist']:>8.2f} ({r['expert_spacing']:.2f})"
                  f"          {r['q_policy']:>10.2f}  {r['q_expert']:>16.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
