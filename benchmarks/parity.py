"""Fixed-seed numbers of all eight algorithms and their main variants, to check that a refactor
changes none of them.

Each case trains briefly from one seed on CartPole-v1 or Pendulum-v1, with moma's own expert and
demonstrations (made in the ``--work`` folder on the first run, then reused). Most cases run
through the experiment runner (``moma.train``); for each, the script keeps every evaluation
return, every final metric and the last logged value of every ``train/`` metric in the run's
``metrics.jsonl``. The ``plain-*`` cases call ``learner.learn(n)`` alone and keep the learner's
last metrics (``plain-adril`` through a callback, the others without one) and the final policy's
actions on a few fixed observations.

The cases: BC (continuous and discrete), AdVIL (plain, and with its collapse detector on a short
loss curve, where it fires), ValueDICE, GAIL, SQIL and AdRIL on Pendulum (SAC) and on CartPole
(soft Q-learning), AdRIL under the paper presets' weighting and sampling, with the Gaussian kernel
and without restarts, DAgger and DAeQuIL. Record before a change, compare after::

    python benchmarks/parity.py record --out parity/before.json --work parity-work
    python benchmarks/parity.py compare parity/before.json --work parity-work
    python benchmarks/parity.py compare parity/before.json --only adril,sqil-discrete

``compare`` lists every difference key by key and exits 1 on any changed value. A key found on
one side only (a renamed or new metric, a case added) is listed apart and fails the comparison
only with ``--strict-keys``. Timing metrics (updates or steps per second, durations) are left out.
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


def timing(key: str) -> bool:
    return any(t in key for t in TIMING)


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


#: Fixed observations the plain cases' final policies act on.
OBSERVATIONS = {
    "Pendulum-v1": [[1.0, 0.0, 0.0], [0.0, 1.0, -2.0], [-1.0, 0.0, 4.0], [0.6, -0.8, 1.0]],
    "CartPole-v1": [[0.0, 0.0, 0.0, 0.0], [0.1, -0.5, 0.05, 0.8], [-0.2, 0.3, -0.1, -0.6], [1.0, 1.0, 0.15, 1.5]],
}


def cases(paths: dict[str, Path]) -> dict[str, dict]:
    """(algorithm, env, data, overrides[, plain steps]) of each run: a few hundred steps or two rounds."""
    offline = {"steps": 600, "log_every": 200, "eval_every": 400, "eval_episodes": 3, "checkpoint_every": 200, "progress": False}
    sac = {"steps": 600, "eval_every": 300, "eval_episodes": 2, "train_freq": 8, "gradient_steps": 8,
           "batch_size": 64, "buffer_size": 10_000}
    dqn = {"steps": 600, "eval_every": 300, "eval_episodes": 2, "buffer_size": 10_000,
           "dqn_target_update_interval": 100}
    adril = {**sac, "f_update_every": 200, "restart_every": 200}
    interactive = {"rounds": 2, "trajs_per_round": 2, "eval_episodes": 2, "expert": str(paths["expert"])}
    # AdVIL's collapse detector on a curve of 60 points (log_every=10), with a low threshold so
    # that it fires inside the run and the learner stops on the detector's choice.
    collapse = {**offline, "batch_size": 64, "log_every": 10, "eval_every": 300, "checkpoint_every": 300,
                "early_stop": True, "collapse_warmup": 5, "collapse_threshold": 2.0, "collapse_spikes": 2,
                "collapse_window": 10}
    pend, cart = str(paths["pendulum"]), str(paths["cartpole"])
    return {
        "bc": dict(algorithm="bc", env="Pendulum-v1", data=pend, overrides=offline),
        "bc-discrete": dict(algorithm="bc", env="CartPole-v1", data=cart, overrides=offline),
        "advil": dict(algorithm="advil", env="Pendulum-v1", data=pend, overrides={**offline, "batch_size": 64}),
        "advil-collapse": dict(algorithm="advil", env="Pendulum-v1", data=pend, overrides=collapse),
        "valuedice": dict(algorithm="valuedice", env="Pendulum-v1", data=pend, overrides={**offline, "batch_size": 64}),
        "gail": dict(algorithm="gail", env="Pendulum-v1", data=pend,
                     overrides={"steps": 1024, "n_envs": 2, "n_steps": 256, "eval_every": 512, "eval_episodes": 2}),
        "sqil": dict(algorithm="sqil", env="Pendulum-v1", data=pend, overrides=sac),
        "sqil-discrete": dict(algorithm="sqil", env="CartPole-v1", data=cart, overrides=dqn),
        "adril": dict(algorithm="adril", env="Pendulum-v1", data=pend, overrides=adril),
        "adril-authors": dict(algorithm="adril", env="Pendulum-v1", data=pend,
                              overrides={**adril, "weighting": "authors", "sampling": "balanced"}),
        "adril-gaussian": dict(algorithm="adril", env="Pendulum-v1", data=pend,
                               overrides={**adril, "kernel": "gaussian", "n_centres": 64}),
        "adril-no-restart": dict(algorithm="adril", env="Pendulum-v1", data=pend, overrides={**adril, "restart_every": None}),
        "adril-discrete": dict(algorithm="adril", env="CartPole-v1", data=cart,
                               overrides={**dqn, "f_update_every": 200, "restart_every": 200}),
        "dagger": dict(algorithm="dagger", env="CartPole-v1", data=None, overrides={**interactive, "updates_per_round": 300}),
        "daequil": dict(algorithm="daequil", env="CartPole-v1", data=None,
                        overrides={**interactive, "updates_per_round": 200, "f_updates_per_round": 100}),
        # plain learner.learn(n), no moma.train (plain-adril with a callback that keeps its points' metrics)
        "plain-advil": dict(algorithm="advil", env="Pendulum-v1", data=pend, plain=500,
                            overrides={"steps": 500, "log_every": 100, "batch_size": 64, "progress": False}),
        "plain-sqil": dict(algorithm="sqil", env="Pendulum-v1", data=pend, plain=400,
                           overrides={**sac, "steps": 400}),
        "plain-adril": dict(algorithm="adril", env="Pendulum-v1", data=pend, plain=400, record=True,
                            overrides={**adril, "steps": 400}),
    }


def run_runner(case: dict, store: Path) -> dict:
    """One case through the experiment runner, in this process: its evaluations, final metrics and
    last train/ metrics."""
    from moma.experiments import RunSpec, run_sweep
    from moma.logging import read_jsonl

    spec = RunSpec(case["algorithm"], case["env"], seed=0, data=case["data"], overrides=case["overrides"])
    summary = run_sweep([spec], store, "inprocess", progress=False, print_plan=False)
    run_dir = store / "runs" / spec.run_id
    if summary.failed:
        raise RuntimeError(f"{spec.run_id} failed: {(run_dir / 'status.json').read_text()}")
    evals = [{"step": e["step"], "returns": e["returns"]} for e in read_jsonl(run_dir / "evals.jsonl")]
    final = json.loads((run_dir / "final.json").read_text())["metrics"]
    train: dict[str, float] = {}
    for row in read_jsonl(run_dir / "metrics.jsonl"):
        train.update({k: v for k, v in row.items() if k.startswith("train/") and not timing(k)})
    return {"evals": evals, "final": {k: v for k, v in final.items() if not timing(k)}, "train": train}


def run_plain(case: dict) -> dict:
    """One case as ``learner.learn(n)`` alone: the learner's last metrics (those its points reported,
    when the case records them with a callback) and the final policy's actions on fixed observations."""
    import moma

    class Recorder(moma.Callback):
        def __init__(self):
            self.last: dict[str, float] = {}
            self.steps: list[int] = []

        def on_point(self, learner, step, metrics):
            self.steps.append(int(step))
            self.last.update({k: float(v) for k, v in metrics.items()})

    cls = moma.get_learner(case["algorithm"])
    learner = cls(case["env"], demos=moma.load_demos(case["data"]), config=cls.Config(**case["overrides"]), seed=0)
    recorder = Recorder()
    learner.learn(case["plain"], callbacks=[recorder] if case.get("record") else [])
    obs = np.asarray(OBSERVATIONS[case["env"]], dtype=np.float32)
    actions = np.asarray(learner.policy.act(obs, deterministic=True), dtype=np.float64)
    metrics = {**(getattr(learner, "last_metrics", None) or {}), **recorder.last}
    out = {"step": int(learner.step)} if not case.get("record") else {"step": int(learner.step), "points": recorder.steps}
    return {**out, "train": {k: float(v) for k, v in metrics.items() if not timing(k)},
            "actions": actions.tolist()}


def run_all(folder: Path, only: list[str] | None = None) -> dict:
    import torch

    torch.set_num_threads(1)
    paths = make_inputs(folder)
    all_cases = cases(paths)
    unknown = sorted(set(only or ()) - all_cases.keys())
    if unknown:
        raise SystemExit(f"no case named {', '.join(unknown)}; known: {', '.join(all_cases)}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, case in all_cases.items():
            if only and name not in only:
                continue
            print(f"{name} ...", flush=True)
            results[name] = run_plain(case) if "plain" in case else run_runner(case, Path(tmp) / name)
    return results


def flatten(results: dict) -> dict[str, object]:
    """``case/section/key`` -> value; evaluations are keyed by their step."""
    flat: dict[str, object] = {}
    for name, r in results.items():
        for section, value in r.items():
            if section == "evals":
                for e in value:
                    flat[f"{name}/evals/step {e['step']}"] = e["returns"]
            elif isinstance(value, dict):
                for key, v in value.items():
                    flat[f"{name}/{section}/{key}"] = v
            else:
                flat[f"{name}/{section}"] = value
    return flat


def same(a: object, b: object) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def compare(before: dict, after: dict) -> tuple[list[str], list[str]]:
    """(value differences, keys on one side only), one line per key."""
    fb, fa = flatten(before), flatten(after)
    diffs = [f"{k}: {fb[k]!r} then, {fa[k]!r} now" for k in sorted(fb.keys() & fa.keys()) if not same(fb[k], fa[k])]
    keys = [f"{k}: only before" for k in sorted(fb.keys() - fa.keys())]
    keys += [f"{k}: only now" for k in sorted(fa.keys() - fb.keys())]
    return diffs, keys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="run every case and write the numbers")
    rec.add_argument("--out", type=Path, required=True)
    cmp_ = sub.add_parser("compare", help="run every case and compare with a recording")
    cmp_.add_argument("recording", type=Path)
    cmp_.add_argument("--strict-keys", action="store_true", help="also fail on keys found on one side only")
    for q in (rec, cmp_):
        q.add_argument("--work", "--inputs", dest="work", type=Path, default=Path("parity-inputs"),
                       help="where the expert and demonstrations are made once and reused")
        q.add_argument("--only", nargs="*", default=None, metavar="CASE[,CASE]", help="run only these cases")
    args = p.parse_args(argv)
    only = [n for item in args.only for n in item.split(",") if n] if args.only else None
    results = run_all(args.work, only)
    if args.command == "record":
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))
        print(f"wrote {args.out}")
        return 0
    before = json.loads(args.recording.read_text())
    if only:
        before = {k: v for k, v in before.items() if k in only}
    diffs, keys = compare(before, results)
    for line in diffs:
        print(line)
    if keys:
        print(f"renamed or new ({len(keys)} keys{'' if args.strict_keys else ', not counted as differences'}):")
        for line in keys:
            print(f"  {line}")
    print(f"{len(results)} cases, {len(diffs)} differences, {len(keys)} keys on one side only")
    return 1 if diffs or (keys and args.strict_keys) else 0


if __name__ == "__main__":
    sys.exit(main())
