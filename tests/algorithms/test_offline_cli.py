"""`moma train bc|advil|valuedice` and train_run under the experiment runner's context: a run
folder with metrics, evaluations, a policy that loads with one call, and exact resume."""

import json
import logging

import numpy as np
import pytest
import torch

from moma.algorithms import bc
from moma.data import save_demos
from moma.experiments import trainers

from .test_offline import one_thread, pendulum_data  # noqa: F401  (one_thread: autouse)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "pendulum.npz"
    save_demos(pendulum_data(n_trajectories=4).dataset, path)
    return path


@pytest.mark.parametrize("algo", ["bc", "advil", "valuedice"])
def test_moma_train_writes_a_run_folder(algo, demos, tmp_path):
    from moma.cli import main
    from moma.policies import load_policy

    out = tmp_path / algo
    code = main(["train", algo, "--env", "Pendulum-v1", "--demos", str(demos), "--n-trajectories", "3", "--seed", "1",
                 "--steps", "40", "--log-every", "20", "--eval-episodes", "1", "--hidden", "16,16",
                 "--batch-size", "32", "--progress", "false", "--out", str(out)])
    assert code == 0
    (out,) = [p for p in (out / "runs").iterdir() if p.is_dir()]  # the store's folder of this run (beside it: its lock)
    policy = load_policy(out / "policy.zip")
    assert policy.act(np.zeros(3)).shape == (1,)
    evals = [json.loads(line) for line in (out / "evals.jsonl").read_text().splitlines()]
    assert evals[-1]["step"] == 40 and evals[-1]["n"] == 1
    assert "train/" in (out / "metrics.csv").read_text()
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["steps"] == 40 and config["config"]["hidden"] == [16, 16]


def test_train_errors_name_the_problem(demos, tmp_path):
    from moma.cli import main

    code = main(["train", "bc", "--env", "Pendulum-v1", "--demos", str(demos), "--n-trajectories", "9",
                 "--steps", "5", "--progress", "false", "--out", str(tmp_path / "x")])
    assert code != 0


def _context(spec, run_dir, checkpoint=None):
    from moma.experiments.context import RunContext
    from moma.logging import MetricsLogger

    logger = MetricsLogger(run_dir, resume=checkpoint["logger"] if checkpoint else None, fresh=checkpoint is None)
    return RunContext(spec, run_dir, logger, logging.getLogger("test"), checkpoint)


def test_resume_continues_exactly(demos, tmp_path, monkeypatch):
    from moma.experiments import RunSpec
    from moma.experiments.context import load_checkpoint_file

    overrides = {"steps": 60, "checkpoint_every": 20, "log_every": 20, "eval_episodes": 1, "hidden": [16, 16], "progress": False}
    spec = RunSpec("bc", "Pendulum-v1", seed=2, data=str(demos), n_trajectories=3, overrides=overrides)

    whole = tmp_path / "whole"
    ctx = _context(spec, whole)
    trainers.train_run(spec, ctx)
    ctx.logger.close()

    broken = tmp_path / "broken"
    real = bc.BCStack.update

    def crash(self, step, batch):
        if step == 45:
            raise RuntimeError("killed")
        return real(self, step, batch)

    monkeypatch.setattr(bc.BCStack, "update", crash)
    ctx = _context(spec, broken)
    with pytest.raises(RuntimeError):
        trainers.train_run(spec, ctx)
    ctx.logger.close()
    monkeypatch.setattr(bc.BCStack, "update", real)
    checkpoint = load_checkpoint_file(broken / "checkpoint.pt")
    assert checkpoint["state"]["learner"]["step"] == 40
    ctx = _context(spec, broken, checkpoint)
    trainers.train_run(spec, ctx)
    ctx.logger.close()
    from moma.training.state import load_state

    a = load_state(whole / "policy.pt")["state_dict"]
    b = load_state(broken / "policy.pt")["state_dict"]
    for x, y in zip(a.values(), b.values()):
        assert torch.equal(x, y)
