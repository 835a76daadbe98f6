"""Evaluate the policy snapshots of an offline quality run and compare the collapse detector's
choice with the last iterate, per seed.

    python benchmarks/offline_eval.py runs/offline/advil-hc-n5 [--episodes 10]

Reads OUT/curve.csv and OUT/seed_K/step_N.zip (written by offline_quality.py), evaluates each
snapshot not yet in OUT/evals.jsonl, replays the detector on each seed's policy-loss curve, and
prints, per seed, every snapshot's J, the detector's choice (the latest snapshot at or before its
chosen step) and the last iterate.

``--average-from STEP`` also evaluates, per seed, the uniform average of the policy parameters of
every snapshot at or after STEP (an averaged iterate: in a game, no-regret play converges on
average while the last iterate may cycle). Like the detector, the rule needs no environment.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
from pathlib import Path

import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=Path)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--key", default="pi_loss")
    p.add_argument("--every", type=int, default=0,
                   help="evaluate only snapshots at multiples of this many steps, the last one and the detector's pick (0: all)")
    p.add_argument("--average-from", type=int, default=None,
                   help="also evaluate the parameter average of the snapshots at or after this step, per seed")
    args = p.parse_args()
    torch.set_num_threads(1)
    from moma.algorithms.collapse import CollapseDetector
    from moma.algorithms.offline import evaluate_policy
    from moma.policies import load_policy

    config = json.loads((args.out / "config.json").read_text())
    env = config["args"]["env"]
    evals_path = args.out / "evals.jsonl"
    done = {}
    if evals_path.exists():
        for line in evals_path.read_text().splitlines():
            if line.strip():
                d = json.loads(line)
                done[(d["seed"], d["step"])] = d["mean"]
    curves = collections.defaultdict(list)
    with open(args.out / "curve.csv") as handle:
        for row in csv.DictReader(handle):
            if row["metric"] == args.key:
                curves[int(row["seed"])].append((int(row["step"]), float(row["value"])))
    snaps = collections.defaultdict(dict)
    for snap in args.out.glob("seed_*/step_*.zip"):
        snaps[int(snap.parent.name[5:])][int(snap.stem[5:])] = snap
    detectors = {seed: CollapseDetector.replay([v for _, v in c], [s for s, _ in c]) for seed, c in curves.items()}
    wanted = set()
    for seed, by_step in snaps.items():
        steps = sorted(by_step)
        wanted |= {(seed, s) for s in steps if not args.every or s % args.every == 0 or s == steps[-1]}
        chosen = detectors[seed].chosen_step() if seed in detectors else None
        if chosen is not None and any(s <= chosen for s in steps):
            wanted.add((seed, max(s for s in steps if s <= chosen)))
    def record(seed, step, policy, **extra):
        """Evaluate ``policy``, keep its mean in ``done`` and append it to evals.jsonl."""
        returns = evaluate_policy(policy, env, args.episodes, 1_000_000)
        done[(seed, step)] = sum(returns) / len(returns)
        with open(evals_path, "a") as handle:
            handle.write(json.dumps({"seed": seed, "step": step, **extra, "mean": done[(seed, step)], "returns": returns}) + "\n")

    for seed, step in sorted(wanted):
        if (seed, step) not in done:
            record(seed, step, load_policy(snaps[seed][step]))
    averages = {}
    if args.average_from is not None:
        for seed, by_step in sorted(snaps.items()):
            steps = sorted(s for s in by_step if s >= args.average_from)
            if not steps:
                continue
            key = f"average_from_{args.average_from}_to_{steps[-1]}"
            if (seed, key) not in done:
                record(seed, key, average_policies([load_policy(by_step[s]) for s in steps]), n_snapshots=len(steps))
            averages[seed] = (key, len(steps), done[(seed, key)])
    done = {k: v for k, v in done.items() if isinstance(k[1], int)}  # the snapshots' own points
    for seed in sorted({s for s, _ in done}):
        points = sorted((st, j) for (s, st), j in done.items() if s == seed)
        det = detectors.get(seed) or CollapseDetector.replay([], [])
        chosen = det.chosen_step()
        pick = [pt for pt in points if chosen is not None and pt[0] <= chosen]
        print(f"seed {seed}: " + ", ".join(f"{st}: {j:.0f}" for st, j in points))
        print(f"  last iterate (step {points[-1][0]}): {points[-1][1]:.1f}; detector: "
              + (f"collapse at {det.onset}, choice step {chosen} -> snapshot {pick[-1][0]}: {pick[-1][1]:.1f}" if pick
                 else "no collapse (keeps the last iterate)"))
        if seed in averages:
            key, n, j = averages[seed]
            print(f"  parameter average of {n} snapshots ({key}): {j:.1f}")


def average_policies(policies):
    """A copy of the first policy whose parameters and buffers are the mean of all the policies'."""
    import copy

    states = [p.state_dict() for p in policies]
    mean = {k: torch.stack([s[k].float() for s in states]).mean(0).to(states[0][k].dtype) for k in states[0]}
    out = copy.deepcopy(policies[0])
    out.load_state_dict(mean)
    return out


if __name__ == "__main__":
    main()
