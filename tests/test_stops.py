"""Every stop of ``moma train`` is clean: SIGTERM mid-run records the run as interrupted, the plain
rerun resumes it from its checkpoint to the numbers of an uninterrupted run, and a rerun never
overwrites a run it finds (a complete one is skipped) unless told ``--overwrite``.

One algorithm per family of trainers: offline (BC), online on SB3 (SQIL), interactive (DAgger).
The sweep's executors have their own kill tests in tests/experiments/test_kill.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from moma.experiments import Store
from moma.logging import MetricsLogger, read_jsonl, read_metrics

FAMILIES = {
    "bc": ["bc", "--env", "Pendulum-v1", "--demos", "{demos}", "--steps", "400", "--log-every", "50",
           "--checkpoint-every", "100", "--eval-episodes", "1", "--hidden", "16,16"],
    "sqil": ["sqil", "--env", "Pendulum-v1", "--demos", "{demos}", "--n-trajectories", "2", "--steps", "400", "--eval-every", "100",
             "--learning-starts", "50", "--gradient-steps", "2", "--train-freq", "8", "--batch-size", "32",
             "--hidden", "16,16", "--eval-episodes", "1"],
    "dagger": ["dagger", "--env", "CartPole-v1", "--expert", "{expert}", "--rounds", "3", "--updates-per-round", "50",
               "--trajs-per-round", "1", "--eval-episodes", "1"],
}


@pytest.fixture(scope="module")
def pendulum_demos(tmp_path_factory) -> Path:
    import moma
    from moma.data import save_demos
    from moma.envs import make_env
    from moma.experts.base import CallableExpert

    env = make_env("Pendulum-v1")
    expert = CallableExpert(lambda obs: np.clip(-8 * np.arctan2(obs[:, 1], obs[:, 0]) - 1.5 * obs[:, 2], -2, 2)[:, None],
                            env.observation_space, env.action_space)
    path = tmp_path_factory.mktemp("demos") / "pendulum.npz"
    save_demos(moma.collect_demos(expert, "Pendulum-v1", n_trajectories=2, seed=0), path)
    return path


def _command(family: str, out: Path, **files) -> list[str]:
    args = [a.format(**{k: str(v) for k, v in files.items()}) for a in FAMILIES[family]]
    return [sys.executable, "-m", "moma.cli", "train", *args, "--out", str(out)]


def _only_run(store: Store) -> Path:
    (run_id,) = store.run_ids()
    return store.run_dir(run_id)


def _files(family, request) -> dict:
    if family == "dagger":
        return {"expert": request.getfixturevalue("cartpole_expert_dir") / "expert.zip"}
    return {"demos": request.getfixturevalue("pendulum_demos")}


def _returns(run_dir: Path) -> list[tuple[int, list[float]]]:
    return [(p["step"], p["returns"]) for p in read_jsonl(run_dir / "evals.jsonl")]


@pytest.mark.parametrize("family", list(FAMILIES))
def test_sigterm_then_rerun_resumes_to_the_uninterrupted_numbers(family, tmp_path, request):
    files = _files(family, request)
    store = Store(tmp_path / "store")
    cmd = _command(family, store.root, **files)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 90
    while not (store.runs_dir.is_dir() and any((store.run_dir(r) / "checkpoint.pt").exists() for r in store.run_ids())):
        if proc.poll() is not None or time.time() > deadline:
            proc.kill()
            raise AssertionError(f"{family} did not reach its first checkpoint: {proc.communicate()}")
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    run_dir = _only_run(store)
    st = json.loads((run_dir / "status.json").read_text())
    assert (st["state"], st["note"]) == ("pending", "interrupted")
    assert (run_dir / "checkpoint.pt").exists()
    times_before = [r["time"] for r in read_metrics(run_dir)]

    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)  # the same command
    assert rerun.returncode == 0, rerun.stderr
    st = json.loads((run_dir / "status.json").read_text())
    assert (st["state"], st["starts"], st["resumed"], st["note"]) == ("complete", 2, True, None)
    times = [r["time"] for r in read_metrics(run_dir)]
    assert times == sorted(times) and times[0] == times_before[0]  # the clock went on, not from 0

    # The numbers of a run never interrupted (in this process: the same code, one import less).
    from moma.cli import main

    ref = Store(tmp_path / "ref")
    assert main(cmd[3:-1] + [str(ref.root)]) == 0
    assert _returns(run_dir) == _returns(_only_run(ref))
    final = json.loads((run_dir / "final.json").read_text())["metrics"]
    assert final == json.loads((_only_run(ref) / "final.json").read_text())["metrics"]


def test_a_rerun_skips_a_complete_run_and_overwrite_starts_it_over(tmp_path, pendulum_demos, capsys):
    from moma.cli import main

    store = Store(tmp_path / "store")
    cmd = _command("bc", store.root, demos=pendulum_demos)[3:]
    assert main(cmd) == 0
    run_dir = _only_run(store)
    evals = _returns(run_dir)
    capsys.readouterr()
    assert main(cmd) == 0  # found complete: not trained again, not overwritten
    assert "already complete" in capsys.readouterr().out
    assert json.loads((run_dir / "status.json").read_text())["starts"] == 1 and _returns(run_dir) == evals
    assert main(cmd + ["--overwrite"]) == 0
    st = json.loads((run_dir / "status.json").read_text())
    assert st["starts"] == 1 and st["state"] == "complete" and _returns(run_dir) == evals


def test_a_resumed_metrics_logger_keeps_its_clock(tmp_path):
    with MetricsLogger(tmp_path, fresh=True, tensorboard=False) as logger:
        logger.log(1, {"loss": 1.0})
        time.sleep(0.05)
        logger.log(2, {"loss": 0.5})
        state = logger.state()
        logger.log(3, {"loss": 0.2})  # after the checkpoint: cut off on resume
    assert state["time"] >= 0.05
    with MetricsLogger(tmp_path, resume=state, tensorboard=False) as logger:
        logger.log(3, {"loss": 0.25})
    rows = read_metrics(tmp_path)
    assert [r["step"] for r in rows] == [1, 2, 3] and rows[2]["time"] >= state["time"]
    # A checkpoint from before the state kept the time: the last row kept gives it.
    old = {k: v for k, v in state.items() if k != "time"}
    with MetricsLogger(tmp_path, resume=old, tensorboard=False) as logger:
        logger.log(3, {"loss": 0.25})
    assert read_metrics(tmp_path)[2]["time"] >= rows[1]["time"]


@pytest.mark.slow  # about 20 s; tests/test_run_folder.py checks the same refusal against a held lock in 2 s
def test_overwrite_while_another_process_trains_the_run_is_refused_and_that_run_goes_on(tmp_path, pendulum_demos, capsys):
    # Two `moma train` processes on one run, the second with --overwrite: it is refused before it
    # removes anything, and the first completes alone, with the numbers of a run never disturbed.
    from moma.cli import main

    store = Store(tmp_path / "store")
    cmd = _command("bc", store.root, demos=pendulum_demos)
    cmd[cmd.index("--steps") + 1] = "4000"  # a few seconds past its first checkpoint, at 100
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 90
    while not (store.runs_dir.is_dir() and any((store.run_dir(r) / "checkpoint.pt").exists() for r in store.run_ids())):
        if first.poll() is not None or time.time() > deadline:
            first.kill()
            raise AssertionError(f"bc did not reach its first checkpoint: {first.communicate()}")
        time.sleep(0.01)
    capsys.readouterr()
    assert main(cmd[3:] + ["--overwrite"]) == 1
    err = capsys.readouterr().err
    assert f"(pid {first.pid}) is running this run; nothing was changed" in err, err
    _, first_err = first.communicate(timeout=120)
    assert first.returncode == 0, first_err
    run_dir = _only_run(store)
    assert len(list(run_dir.glob("events.out.tfevents.*"))) == 1
    st = json.loads((run_dir / "status.json").read_text())
    assert (st["state"], st["starts"], st["pid"]) == ("complete", 1, first.pid)
    ref = Store(tmp_path / "ref")
    assert main(cmd[3:-1] + [str(ref.root)]) == 0
    assert _returns(run_dir) == _returns(_only_run(ref))
