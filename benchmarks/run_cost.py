"""What one paper-scale run of each kind costs on this machine, and where the time goes.

    python benchmarks/run_cost.py [--kinds bc,valuedice,advil,gail,sqil,adril] [--envs HalfCheetahBulletEnv-v0,AntBulletEnv-v0]

For each learner and environment it trains a slice of a paper-scale run (the paper's Config, the
paper's demonstrations, one torch thread), times the slice's updates (offline) or environment
steps and their updates (online), times one evaluation (10 episodes of up to 1000 steps, the
paper's C.2), and prints the whole run's cost as (training budget / measured rate) + (evaluations
of the run x one evaluation), beside the estimate ``moma reproduce`` uses before runs of that kind
have finished in its store (``moma.experiments.figures._estimate``) and their ratio.

The rates are those of this process beside whatever else the machine runs: measure it with the
load the sweep will have (``moma reproduce --workers 2`` on 2 cores: one other busy process).
The first evaluation of a slice runs a barely trained policy; an episode that ends early (Ant's
falls) is counted as its steps, and the evaluation's cost is scaled to 10 full episodes.
"""

from __future__ import annotations

import argparse
import time

KINDS = ("bc", "valuedice", "advil", "gail", "sqil", "adril")
HALF_CHEETAH, ANT = "HalfCheetahBulletEnv-v0", "AntBulletEnv-v0"
#: The slice each kind trains (its unit: updates offline, environment steps online).
SLICE = {"bc": 3000, "valuedice": 600, "advil": 300, "gail": 4096, "sqil": 2500, "adril": 2500}
EPISODE_STEPS, EPISODES = 1000, 10


def evaluations(kind: str, cfg, budget: int) -> int:
    """Evaluations in one run of the paper's figure: offline learners evaluate at the end only
    (``eval_every=0``), online ones every ``eval_every`` environment steps and at step 0."""
    every = getattr(cfg, "eval_every", None)
    if every is None:
        return budget // cfg.eval_every + 1
    return budget // every + 1 if every else 1


def measure(kind: str, env_id: str) -> dict:
    import moma
    from moma.algorithms import get_learner
    from moma.experiments.figures import _demos, _estimate
    from moma.experiments.spec import RunSpec

    n_trajectories = {"bc": 5, "valuedice": 5, "advil": 5}.get(kind, 5 if env_id == HALF_CHEETAH else 20)
    Learner = get_learner(kind)
    demos = moma.load_demos(_demos(env_id), trusted=True).first(n_trajectories)
    overrides = {"steps": 100_000} if kind == "advil" and env_id == ANT else {}  # the figure's Ant budget
    cfg = Learner.config_for(env_id, progress=False, **overrides) if kind in ("bc", "valuedice", "advil") else Learner.config_for(env_id, **overrides)
    budget = cfg.steps
    learner = Learner(env_id, demos=demos, config=cfg, seed=0)
    learner.learn(min(100, SLICE[kind] // 10))  # warm-up: building the model, the first batches
    start, t0 = learner.step, time.perf_counter()
    learner.learn(SLICE[kind])
    train_s = time.perf_counter() - t0
    rate = (learner.step - start) / train_s  # PPO and SAC take whole rollouts: more than asked
    t0 = time.perf_counter()
    result = moma.evaluate(learner.policy, env_id, n_episodes=EPISODES)
    eval_s = time.perf_counter() - t0
    steps = max(1, int(sum(result.lengths)))
    eval_full_s = eval_s * (EPISODES * EPISODE_STEPS) / steps
    n_evals = evaluations(kind, cfg, budget)
    spec = RunSpec(kind, env_id, seed=0, data=_demos(env_id), n_trajectories=n_trajectories)
    total = budget / rate + n_evals * eval_full_s
    return dict(kind=kind, env=env_id, budget=budget, rate=rate, train_s=budget / rate, n_evals=n_evals,
                eval_s=eval_full_s, total_s=total, estimate_s=_estimate(spec, "paper"))


def hms(seconds: float) -> str:
    h, rem = divmod(int(round(seconds)), 3600)
    return f"{h}h{rem // 60:02d}m" if h else f"{rem // 60}m{rem % 60:02d}s"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kinds", default=",".join(KINDS))
    p.add_argument("--envs", default=f"{HALF_CHEETAH},{ANT}")
    args = p.parse_args()
    from moma.threads import configure_threads

    configure_threads(1)
    print("kind       env                       budget   rate (unit/s)  training  evals x one   run     estimate  estimate/run")
    for env_id in args.envs.split(","):
        for kind in args.kinds.split(","):
            r = measure(kind, env_id)
            print(f"{r['kind']:<10} {r['env']:<25} {r['budget']:>7} {r['rate']:>12.1f}   {hms(r['train_s']):>8}  "
                  f"{r['n_evals']:>3} x {r['eval_s']:>5.1f}s  {hms(r['total_s']):>7}  {hms(r['estimate_s']):>8}  "
                  f"{r['estimate_s'] / r['total_s']:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
