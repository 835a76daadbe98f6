"""Side by side, what separates two online runs (e.g. AdRIL seed 0, which reaches the expert, and
seed 1, which does not): per bin of environment steps, J, and the means of what SAC imitation runs
log once a round (the critic on expert and on learner rows, the entropy coefficient, the policy's
actions at the expert's states, the learner rows' rewards).

    python benchmarks/online_diagnose.py RUN_DIR_A RUN_DIR_B [--every 25000]

A run folder is a store's ``runs/<run id>`` (it holds metrics.jsonl and evals.jsonl).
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs=2, type=Path)
    p.add_argument("--every", type=int, default=25_000, help="environment steps per bin")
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
