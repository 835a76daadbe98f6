"""Fixed-seed numbers of all eight algorithms, to check that a refactor changes none of them.

Each algorithm trains briefly from one seed on CartPole-v1 or Pendulum-v1, with moma's own expert
and demonstrations (made here, in the output folder, on the first run), and the script writes
every evaluation return and every final metric it got. Record before a change, compare after::

    python benchmarks/parity.py record --out parity/before.json
    python benchmarks/parity.py compare parity/before.json      # runs again, lists every difference

Timing metrics (updates or steps per second, durations) are left out of the comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Metrics that measure time, not learning.
TIMING = ("per_s", "_s", "duration", "time")


def pendulum_controller(obs: np.ndarray) -> np.ndarray:
    """A fixed energy-shaping swing-up for Pendulum (not an expert; it only has to be deterministic)."""
    cos, sin, vel = obs[:, 0], obs[:, 1], obs[:, 2]
    theta = np.arctan2(sin, cos)
    return np.clip(-(8.0 * theta + 1.5 * vel), -2.0, 2.0).reshape(-1, 1)


def make_inputs(folder: Path) -> dict[str, Path]:
    """The CartPole expert (PPO, 4096 steps), 5 CartPole and 5 Pendulum demonstrations."""
    from moma.data import save_demos
    from moma.envs import make_env
    from moma.experts import collect_demos
    from moma.experts.base import CallableExpert
    from moma.experts.train import train_expert

    folder.mkdir(parents=True, exist_ok=True)
    expert_dir = folder / "cartpole-expert"
    if not (expert_dir / "expert.json").exists():
        train_expert("CartPole-v1", expert_dir, total_timesteps=4096, seed=0, progress_bar=False, eval_episodes=0)
    paths = {"expert": expert_dir, "cartpole": folder / "cartpole.npz", "pendulum": folder / "pendulum.npz"}
    if not paths["cartpole"].exists():
        from moma.experts import load_expert

        save_demos(collect_demos(load_expert(expert_dir, "CartPole-v1"), "CartPole-v1", 5, seed=0), paths["cartpole"])
    if not paths["pendulum"].exists():
        env = make_env("Pendulum-v1")
        expert = CallableExpert(pendulum_controller, env.observation_space, env.action_space, name="swing-up")
        save_demos(collect_demos(expert, "Pendulum-v1", 5, seed=0), paths["pendulum"])
    return paths


def cases(paths: dict[str, Path]) -> dict[str, dict]:
    """(algorithm, env, data, overrides) of each run: a few hundred steps or two rounds."""
    offline = {"steps": 600, "log_every": 200, "eval_every": 400, "eval_episodes": 3, "checkpoint_every": 200, "progress": False}
    sac = {"total_timesteps": 600, "eval_freq": 300, "eval_episodes": 2, "train_freq": 8, "gradient_steps": 8,
           "batch_size": 64, "buffer_size": 10_000}
    interactive = {"rounds": 2, "trajs_per_round": 2, "eval_episodes": 2, "expert": str(paths["expert"])}
    pend, cart = str(paths["pendulum"]), str(paths["cartpole"])
    return {
        "bc": dict(algorithm="bc", env="Pendulum-v1", data=pend, overrides=offline),
        "bc-discrete": dict(algorithm="bc", env="CartPole-v1", data=cart, overrides=offline),
        "advil": dict(algorithm="advil", env="Pendulum-v1", data=pend, overrides={**offline, "batch_size": 64}),
        "valuedice": dict(algorithm="valuedice", env="Pendulum-v1", data=pend, overrides={**offline, "batch_size": 64}),
        "gail": dict(algorithm="gail", env="Pendulum-v1", data=pend,
                     overrides={"total_timesteps": 1024, "n_envs": 2, "n_steps": 256, "eval_freq": 512, "eval_episodes": 2}),
        "sqil": dict(algorithm="sqil", env="Pendulum-v1", data=pend, overrides=sac),
        "adril": dict(algorithm="adril", env="Pendulum-v1", data=pend,
                      overrides={**sac, "f_update_freq": 200, "restart_every": 200}),
        "dagger": dict(algorithm="dagger", env="CartPole-v1", data=None, overrides={**interactive, "steps": 300}),
        "daequil": dict(algorithm="daequil", env="CartPole-v1", data=None,
                        overrides={**interactive, "pi_steps": 200, "f_steps": 100}),
    }


def run_runner(case: dict, store: Path) -> dict:
    """One case through the experiment runner, in this process; its evaluations and final metrics."""
    from moma.experiments import RunSpec, run_sweep
    from moma.logging import read_jsonl

    spec = RunSpec(case["algorithm"], case["env"], seed=0, data=case["data"], overrides=case["overrides"])
    summary = run_sweep([spec], store, "inprocess", progress=False, print_plan=False)
    run_dir = store / "runs" / spec.run_id
    if summary.failed:
        raise RuntimeError(f"{spec.run_id} failed: {(run_dir / 'status.json').read_text()}")
    evals = [{"step": e["step"], "returns": e["returns"]} for e in read_jsonl(run_dir / "evals.jsonl")]
    final = json.loads((run_dir / "final.json").read_text())["metrics"]
    return {"evals": evals, "final": {k: v for k, v in final.items() if not any(t in k for t in TIMING)}}


def run_all(folder: Path, only: list[str] | None = None) -> dict:
    import torch

    torch.set_num_threads(1)
    paths = make_inputs(folder)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, case in cases(paths).items():
            if only and name not in only:
                continue
            print(f"{name} ...", flush=True)
            results[name] = run_runner(case, Path(tmp) / name)
    return results


def differences(before: dict, after: dict) -> list[str]:
    out = []
    for name in sorted(before.keys() | after.keys()):
        if name not in before or name not in after:
            out.append(f"{name}: only in {'after' if name in after else 'before'}")
            continue
        b, a = before[name], after[name]
        if b["evals"] != a["evals"]:
            out.append(f"{name}: evaluations differ: {b['evals']} then, {a['evals']} now")
        for key in sorted(b["final"].keys()):
            vb, va = b["final"].get(key), a["final"].get(key)
            same = vb == va or (isinstance(vb, float) and isinstance(va, float) and math.isnan(vb) and math.isnan(va))
            if not same:
                out.append(f"{name}: final {key}: {vb!r} then, {va!r} now")
    return out


def added_keys(before: dict, after: dict) -> dict[str, list[str]]:
    """Final metrics that only the new run reports (not a change of any number)."""
    return {n: sorted(after[n]["final"].keys() - before[n]["final"].keys()) for n in before.keys() & after.keys()
            if after[n]["final"].keys() - before[n]["final"].keys()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="run every case and write the numbers")
    rec.add_argument("--out", type=Path, required=True)
    cmp_ = sub.add_parser("compare", help="run every case and compare with a recording")
    cmp_.add_argument("recording", type=Path)
    for q in (rec, cmp_):
        q.add_argument("--inputs", type=Path, default=Path("parity-inputs"), help="where the expert and demos are made once")
        q.add_argument("--only", nargs="*", default=None, help="run only these cases")
    args = p.parse_args(argv)
    results = run_all(args.inputs, args.only)
    if args.command == "record":
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))
        print(f"wrote {args.out}")
        return 0
    before = json.loads(args.recording.read_text())
    if args.only:
        before = {k: v for k, v in before.items() if k in args.only}
    diffs = differences(before, results)
    for line in diffs:
        print(line)
    for name, keys in sorted(added_keys(before, results).items()):
        print(f"{name}: new final metrics {', '.join(keys)}")
    print(f"{len(results)} cases, {len(diffs)} differences")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
