"""In-process, pool and Ray executors give the same numbers on the same seeds."""

from __future__ import annotations

import io
import sys

import pytest
from rich.console import Console

from moma.errors import MomaError
from moma.experiments import RayExecutor, RunSpec, register_trainer, run_sweep

from .helpers import results, status, toy_spec

# Registered here, in the driver only: workers get the import path with each job, not the registry.
register_trainer("toy-alias", "moma.experiments.toy:train_run")
SPECS = [toy_spec(seed=s, n=n) for s in (0, 1) for n in (2, 8)] + [
    RunSpec("toy-alias", "toy-env", seed=3, n_trajectories=2, overrides={"steps": 40})
]


def _sweep(specs, store_dir, executor, **kw):
    return run_sweep(specs, store_dir, executor, progress=False, console=Console(file=io.StringIO()), **kw)


@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    store = tmp_path_factory.mktemp("inprocess")
    summary = _sweep(SPECS, store, "inprocess")
    assert len(summary.completed) == len(SPECS)
    return results(store)


def test_the_pool_matches_in_process(tmp_path, reference):
    summary = _sweep(SPECS, tmp_path, "local", workers=2)
    assert summary.ok and len(summary.completed) == len(SPECS)
    assert results(tmp_path) == reference
    pids = {status(tmp_path, s.run_id)["pid"] for s in SPECS}
    import os

    assert os.getpid() not in pids  # ran in workers


def test_ray_matches_in_process_and_isolates_failures(tmp_path, reference, ray_session):
    bad = toy_spec(seed=5, fail_at_step=10)
    summary = _sweep(SPECS + [bad], tmp_path, RayExecutor(workers=2))
    assert sorted(summary.completed) == sorted(s.run_id for s in SPECS)
    assert [r for r, _ in summary.failed] == [bad.run_id]
    assert results(tmp_path) == reference
    assert ray_session.is_initialized()  # an executor does not shut down a session it did not start
    # Run again through the named executor: everything is complete, nothing is resubmitted.
    again = _sweep(SPECS, tmp_path, "ray")
    assert len(again.skipped) == len(SPECS) and not again.completed


def test_ray_missing_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(MomaError, match=r"moma-il\[ray\]"):
        _sweep(SPECS[:1], tmp_path, "ray")


def test_a_real_algorithm_gives_the_same_numbers_on_every_executor(tmp_path, ray_session):
    """Behavioural cloning (moma.algorithms.bc) on moma's own CartPole demos: a tiny sweep of
    two seeds through the in-process, pool and Ray executors lands identical results."""
    import gymnasium as gym
    import numpy as np

    from moma.data import save_demos
    from moma.experts import CallableExpert, collect_demos

    rule = CallableExpert(lambda obs: (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64),
                          gym.spaces.Box(-np.inf, np.inf, (4,)), gym.spaces.Discrete(2))
    demos = save_demos(collect_demos(rule, "CartPole-v1", 2, seed=0), tmp_path / "demos.npz")
    overrides = {"steps": 60, "log_every": 20, "eval_episodes": 2, "checkpoint_every": 30, "progress": False}
    specs = [RunSpec("bc", "CartPole-v1", seed=s, data=str(demos), n_trajectories=2, overrides=overrides) for s in (0, 1)]
    stores = {name: tmp_path / name for name in ("inprocess", "local", "ray")}
    for name, store in stores.items():
        executor = RayExecutor(workers=2) if name == "ray" else name
        summary = _sweep(specs, store, executor, **({"workers": 2} if name == "local" else {}))
        assert summary.ok and len(summary.completed) == 2, (name, summary.failed)

    def numbers(store):  # everything but the wall-clock speed, which no executor can repeat
        return {run: ({k: v for k, v in final.items() if k != "updates_per_s"}, evals) for run, (final, evals) in results(store).items()}

    reference = numbers(stores["inprocess"])
    assert len(reference) == 2 and all(evals for _, evals in reference.values())
    assert all("accuracy" in final for final, _ in reference.values())
    assert numbers(stores["local"]) == reference
    assert numbers(stores["ray"]) == reference
