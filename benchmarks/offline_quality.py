"""Quality runs of the offline learners on the paper's demonstrations, several seeds stacked in
one process, with policy snapshots for checkpoint-level evaluation.

    python benchmarks/offline_quality.py advil --n-trajectories 5 --seeds 0,1,2 --steps 50000 \
        --snapshot-every 5000 --out runs/offline/advil-hc-n5

writes OUT/curve.csv (step, seed, metric, value: the chunk-mean metrics, the policy loss among
them) and OUT/seed_K/step_N.zip (MomaPolicy snapshots). ``--eval`` evaluates each snapshot as it
is written (10 episodes); ``offline_eval.py OUT`` evaluates them from another process instead and compares the
collapse detector's choice with the last iterate.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import time
from pathlib import Path

import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("algorithm", choices=["bc", "advil", "valuedice"])
    p.add_argument("--env", default="HalfCheetahBulletEnv-v0")
    p.add_argument("--demos", default=None, help="default: the paper's demos of --env")
    p.add_argument("--n-trajectories", type=int, default=5)
    p.add_argument("--seeds", default="0")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--snapshot-every", type=int, default=5000)
    p.add_argument("--eval", action="store_true", help="evaluate each snapshot here (10 episodes)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--set", action="append", default=[], help="config override FIELD=VALUE (JSON value)")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    from moma.algorithms import offline as O
    from moma.paths import paper_experts_dir

    module = importlib.import_module(f"moma.algorithms.{args.algorithm}")
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    if args.steps is not None:
        overrides["steps"] = args.steps
    cfg = module.Config(**{**overrides, "progress": False})
    seeds = [int(s) for s in args.seeds.split(",")]
    demos = args.demos or str(paper_experts_dir() / args.env / "demos.npz")
    data = O.load_data(demos, args.env, args.n_trajectories, trusted=True, normalize_obs=cfg.normalize_obs,
                       normalize_eps=cfg.normalize_eps)
    learner = module.STACK(cfg, data, seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "config.json").write_text(json.dumps({"args": vars(args) | {"out": str(args.out)},
                                                      "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}},
                                                     indent=1, default=str))
    curve = open(args.out / "curve.csv", "w", newline="")
    writer = csv.writer(curve)
    writer.writerow(["step", "seed", "metric", "value"])
    evals = open(args.out / "evals.jsonl", "a")
    t0 = time.time()

    def on_chunk(step, means):
        for key, values in means.items():
            for k, seed in enumerate(seeds):
                writer.writerow([step, seed, key, f"{values[k]:.6g}"])
        curve.flush()
        if step % args.snapshot_every == 0 or step == cfg.steps:
            for k, seed in enumerate(seeds):
                path = args.out / f"seed_{seed}" / f"step_{step}.zip"
                path.parent.mkdir(exist_ok=True)
                learner.policy(k).save(path)
                if args.eval:
                    returns = O.evaluate_policy(learner.policy(k), args.env, 10, 1_000_000)
                    evals.write(json.dumps({"seed": seed, "step": step, "mean": sum(returns) / len(returns),
                                            "returns": returns}) + "\n")
                    evals.flush()
            print(f"step {step}: {time.time() - t0:.0f} s, "
                  + ", ".join(f"{k}={v.mean():.4g}" for k, v in means.items() if k in ("pi_loss", "f_loss", "loss", "mse", "objective")),
                  flush=True)

    O.fit(learner, cfg.steps, log_every=cfg.log_every, on_chunk=on_chunk, progress=False)
    print(f"done: {cfg.steps} updates x {len(seeds)} seeds in {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
