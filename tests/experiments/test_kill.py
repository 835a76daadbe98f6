"""SIGKILL a whole sweep (driver and pool workers) mid-run; the next sweep loses and repeats nothing.
SIGTERM or SIGKILL of the driver alone stops its workers (pool and local Ray) and marks their runs."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from rich.console import Console

from moma.experiments import RunSpec, Store, run_sweep
from moma.experiments.executors import STOP_GRACE_S, _ray_job
from moma.experiments.jobs import execute_job, make_job
from moma.experiments.store import pid_alive
from moma.experiments.toy import count_starts
from moma.logging import MetricsLogger, read_metrics

from .helpers import results, stall_tensorboard, toy_spec

SLOW = {"sleep_per_step": 0.012}  # 60 steps: about 0.8 s a run
SEEDS = range(6)

_SWEEP = textwrap.dedent(
    """
    import sys
    from moma.experiments import RunSpec, run_sweep
    specs = [RunSpec.from_dict(d) for d in __import__("json").loads(sys.argv[2])]
    run_sweep(specs, sys.argv[1], executor="local", workers=2, progress=False)
    """
)


def _states(store: Store) -> dict[str, str]:
    return {run_id: store.state(run_id) for run_id in store.run_ids()}


def test_kill_mid_sweep_then_resume(tmp_path):
    specs = [toy_spec(seed=s, **SLOW) for s in SEEDS]
    store = Store(tmp_path / "store")
    payload = json.dumps([s.to_dict() for s in specs])
    proc = subprocess.Popen([sys.executable, "-c", _SWEEP, str(store.root), payload], start_new_session=True)
    # Kill once two runs are complete and another is running past its first checkpoint.
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            states = _states(store)
            mid_run = [r for r, s in states.items() if s == "running" and (store.run_dir(r) / "checkpoint.pt").exists()]
            if list(states.values()).count("complete") >= 2 and mid_run:
                break
            time.sleep(0.02)
        else:
            raise AssertionError(f"the sweep did not get going: {_states(store)}")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, the forkserver and the workers
        proc.wait()

    after_kill = _states(store)
    done_before = {r for r, s in after_kill.items() if s == "complete"}
    cut = {r for r, s in after_kill.items() if s in ("interrupted", "running")}
    checkpointed = {r for r in cut if (store.run_dir(r) / "checkpoint.pt").exists()}
    assert len(done_before) >= 2 and checkpointed
    for run_id in store.run_ids():  # nothing torn: every status and spec parses
        json.loads((store.run_dir(run_id) / "status.json").read_text())
        RunSpec.from_dict(json.loads((store.run_dir(run_id) / "spec.json").read_text()))
    time.sleep(0.2)
    assert all(store.state(r) == "interrupted" for r in cut)  # dead processes, seen as such

    summary = run_sweep(specs, store.root, "inprocess", progress=False, console=Console(file=io.StringIO()))
    assert summary.ok and set(summary.skipped) == done_before
    assert set(summary.completed) == {s.run_id for s in specs} - done_before
    for spec in specs:
        st = store.status(spec.run_id)
        run_dir = store.run_dir(spec.run_id)
        assert st["state"] == "complete"
        if spec.run_id in done_before:  # not repeated
            assert st["starts"] == 1 and count_starts(run_dir) == 1
        if spec.run_id in cut:  # started again, from its checkpoint where it had one
            assert st["starts"] == 2 and count_starts(run_dir) == 2
            assert st["resumed"] == (spec.run_id in checkpointed)
        steps = [r["step"] for r in read_metrics(run_dir) if "train/loss" in r]
        assert steps == list(range(10, 61, 10))  # every step logged exactly once

    # And the numbers are those of a sweep that was never interrupted.
    fast = [toy_spec(seed=s) for s in SEEDS]
    run_sweep(fast, tmp_path / "ref", "inprocess", progress=False, console=Console(file=io.StringIO()))
    ours = {s.seed: results(store.root)[s.run_id] for s in specs}
    ref = {s.seed: results(tmp_path / "ref")[s.run_id] for s in fast}
    assert ours == ref


_TERM = textwrap.dedent(
    """
    import argparse, json, sys
    from moma import cli
    from moma.experiments import RunSpec, run_sweep
    spec = RunSpec.from_dict(json.loads(sys.argv[2]))

    def sweep(args):
        return 0 if run_sweep([spec], sys.argv[1], executor="inprocess", progress=False).ok else 1

    def build_parser():
        parser = argparse.ArgumentParser()
        parser.add_argument("--debug", action="store_true")
        parser.set_defaults(func=sweep)
        return parser

    cli.build_parser = build_parser
    sys.exit(cli.main([]))
    """
)


def test_sigterm_stops_a_command_as_an_interrupt_and_the_rerun_resumes(tmp_path):
    spec = toy_spec(seed=3, steps=200, eval_every=20, checkpoint_every=20, sleep_per_step=0.02)
    store = Store(tmp_path / "store")
    args = [sys.executable, "-c", _TERM, str(store.root), json.dumps(spec.to_dict())]
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (store.run_dir(spec.run_id) / "checkpoint.pt").exists():
        assert time.time() < deadline and proc.poll() is None, "the run did not reach its first checkpoint"
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM and "terminated (SIGTERM)" in err
    st = json.loads((store.run_dir(spec.run_id) / "status.json").read_text())
    assert st["state"] == "pending" and st["note"] == "interrupted"  # not left "running"
    assert "interrupted" in (store.run_dir(spec.run_id) / "log.txt").read_text()
    # The rerun resumes from the checkpoint and ends with the numbers of an uninterrupted run.
    rerun = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert json.loads((store.run_dir(spec.run_id) / "status.json").read_text())["starts"] == 2
    run_sweep([spec], tmp_path / "ref", executor="inprocess", progress=False, print_plan=False)
    assert results(store.root) == results(tmp_path / "ref")


# -- stopping the driver of a pool sweep alone (kill PID, timeout), not its whole group ---------

_REPRODUCE = textwrap.dedent(
    """
    import dataclasses, signal, sys
    # "1": as a script's `moma reproduce ... &` starts it (the shell ignores SIGINT); "0": as a
    # terminal does, whatever the pytest process inherited
    signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[4] == "1" else signal.default_int_handler)
    from moma import cli
    from moma.experiments.registry import get_figure, register_figure
    toy = get_figure("toy")
    slow = [dataclasses.replace(s, overrides={**s.overrides, "sleep_per_step": float(sys.argv[3]), "checkpoint_every": 20})
            for s in toy.runs("quick")[:4]]
    register_figure("toy-slow", dataclasses.replace(toy, name="toy-slow", build_runs=lambda scale: slow))
    sys.exit(cli.main(["reproduce", "toy-slow", "--executor", sys.argv[2], "--workers", "2",
                       "--no-progress", "--out", sys.argv[1]]))
    """
)


def _processes() -> dict[int, tuple[str, int, int]]:
    """pid -> (state, parent pid, process group) of every process, from /proc (no psutil here)."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    state, ppid, pgrp = handle.read().rsplit(")", 1)[1].split()[:3]
            except (OSError, ValueError):
                continue
            out[int(entry)] = (state, int(ppid), int(pgrp))
    return out


def _alive_in_group(pgid: int) -> list[int]:
    """Pids of the live (not zombie) processes of process group ``pgid``."""
    return [pid for pid, (state, _, pgrp) in _processes().items() if pgrp == pgid and state != "Z"]


def _start_reproduce(store: Store, executor: str = "local", sleep_per_step: float = 0.01,
                     ignore_sigint: bool = False) -> subprocess.Popen:
    """``moma reproduce`` of 4 slow toy runs, returned once a run is past its first checkpoint."""
    args = [sys.executable, "-c", _REPRODUCE, str(store.root), executor, str(sleep_per_step), str(int(ignore_sigint))]
    proc = subprocess.Popen(args,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 60
    while not any(s == "running" and (store.run_dir(r) / "checkpoint.pt").exists() for r, s in _states(store).items()):
        if time.time() > deadline or proc.poll() is not None:
            os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError(f"the sweep did not get going: {_states(store)}, {proc.communicate()}")
        time.sleep(0.02)
    return proc


def _ends(store: Store, run_ids) -> dict[str, str]:
    """How each run ended: "interrupted" (pending, noted interrupted), "complete", or its raw state."""
    out = {}
    for run_id in run_ids:
        st = store.status(run_id)
        if (st["state"], st["note"]) == ("pending", "interrupted"):
            out[run_id] = "interrupted"
        else:
            out[run_id] = "complete" if st["state"] == "complete" else f"{st['state']} ({st['note']})"
    return out


def _gone_within(pgid: int, seconds: float) -> list[int]:
    deadline = time.time() + seconds
    while (alive := _alive_in_group(pgid)) and time.time() < deadline:
        time.sleep(0.05)
    if alive:
        os.killpg(pgid, signal.SIGKILL)  # leave nothing behind, then fail
    return alive


def _sweep_again(store: Store):
    specs = [RunSpec.from_dict(json.loads((store.run_dir(r) / "spec.json").read_text())) for r in store.run_ids()]
    return run_sweep(specs, store.root, "inprocess", progress=False, console=Console(file=io.StringIO()))


def test_sigterm_to_the_driver_alone_stops_its_workers_and_marks_their_runs(tmp_path):
    store = Store(tmp_path / "store")
    proc = _start_reproduce(store)
    running = {r for r, s in _states(store).items() if s == "running"}
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)  # the driver only, as kill PID and timeout do
    _, err = proc.communicate(timeout=30)
    assert time.time() - t0 < 5, "the driver took too long to stop"
    assert proc.returncode == 128 + signal.SIGTERM and "terminated (SIGTERM)" in err
    assert _gone_within(proc.pid, 5) == []  # no worker trains on
    # Recorded by their workers as interrupted, not left "running"; a run that was near its end
    # when the states were read may have completed before the signal reached its worker.
    ends = _ends(store, running)
    assert "interrupted" in ends.values() and set(ends.values()) <= {"interrupted", "complete"}, ends
    for run_id in (r for r, end in ends.items() if end == "interrupted"):
        assert "interrupted" in (store.run_dir(run_id) / "log.txt").read_text()
    assert "running" not in _states(store).values()

    summary = _sweep_again(store)  # what rerunning moma reproduce does, in this process
    assert summary.ok and set(summary.completed) | set(summary.skipped) == set(store.run_ids())
    interrupted = [r for r, end in ends.items() if end == "interrupted"]
    resumed = [r for r in interrupted if store.status(r)["resumed"]]  # the one past its first checkpoint, at least
    assert resumed and all(store.status(r)["starts"] == 2 and store.status(r)["note"] is None for r in interrupted)


def test_sigkill_of_the_driver_stops_its_workers(tmp_path):
    store = Store(tmp_path / "store")
    proc = _start_reproduce(store)
    running = {r for r, s in _states(store).items() if s == "running"}
    proc.kill()  # the driver only; its workers notice (PR_SET_PDEATHSIG, or their watch thread)
    proc.wait()
    assert _gone_within(proc.pid, 5) == []
    ends = _ends(store, running)  # interrupted, or completed before the kill reached its worker
    assert "interrupted" in ends.values() and set(ends.values()) <= {"interrupted", "complete"}, ends
    assert _sweep_again(store).ok


def test_a_worker_whose_driver_is_gone_stops_by_its_watch_thread(tmp_path):
    # The portable fallback alone: a driver pid that is already gone gets the SIGTERM within ~1 s.
    code = textwrap.dedent(
        """
        import signal, subprocess, sys, time
        from moma.experiments import executors
        gone = subprocess.Popen([sys.executable, "-c", "pass"]); gone.wait()
        signal.signal(signal.SIGTERM, lambda *a: sys.exit(7))
        executors._stop_with_parent(gone.pid)
        time.sleep(10)
        """
    )
    t0 = time.time()
    done = subprocess.run([sys.executable, "-c", code], timeout=30)
    assert done.returncode == 7 and time.time() - t0 < 8


def _tree(pid: int) -> set[int]:
    """``pid`` and its descendants now."""
    children: dict[int, list[int]] = {}
    for child, (_, ppid, _) in _processes().items():
        children.setdefault(ppid, []).append(child)
    found, todo = set(), [pid]
    while todo:
        found.add(todo[-1])
        todo.extend(children.get(todo.pop(), []))
    return found


@pytest.mark.parametrize("ignore_sigint", [False, True], ids=["foreground", "sigint-ignored"])
def test_sigterm_to_a_ray_driver_stops_its_local_cluster(tmp_path, ignore_sigint):
    pytest.importorskip("ray")
    store = Store(tmp_path / "store")
    # Runs of about 5 s (100 steps), stopped about 1 s in: a stop that did not interrupt its
    # task lets both runs complete within the driver's 5-s grace, and the test fails. With SIGINT
    # ignored by the driver, as under a script's `&`, its Ray workers inherited that and could
    # not be interrupted (a full pytest run started that way failed here). The driver stops its
    # tasks through a stop file, not ray.cancel, which crashed it now and then (exit 1).
    proc = _start_reproduce(store, "ray", sleep_per_step=0.05, ignore_sigint=ignore_sigint)
    running = {r for r, s in _states(store).items() if s == "running"}
    cluster = _tree(proc.pid)  # raylet, GCS, the task workers (in process groups of their own)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM and "terminated (SIGTERM)" in err, (proc.returncode, err[-3000:])
    ends = _ends(store, running)  # the stopped tasks recorded their runs as interrupted (or completed first)
    assert "interrupted" in ends.values() and set(ends.values()) <= {"interrupted", "complete"}, ends
    deadline = time.time() + 10
    while (alive := [p for p in cluster if pid_alive(p)]) and time.time() < deadline:
        time.sleep(0.1)
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert alive == []


def test_a_ray_task_stops_its_run_on_the_drivers_stop_file(tmp_path):
    # _ray_job itself, in this (main) thread: the stop file written 0.3 s into a 1.2-s run
    # interrupts the run, which records itself interrupted, and the task returns (no ray.cancel);
    # a task that starts after the stop returns without running.
    store = Store(tmp_path / "store")
    spec = toy_spec(seed=0, sleep_per_step=0.02)
    stop_file = tmp_path / "store" / ".stop-test"
    job = {**make_job(spec, store, capture=False), "stop_file": str(stop_file)}
    threading.Timer(0.3, stop_file.touch).start()
    t0 = time.monotonic()
    outcome = _ray_job(job)
    assert outcome == {"run_id": spec.run_id, "state": "interrupted"} and time.monotonic() - t0 < 1.0
    st = store.status(spec.run_id)
    assert (st["state"], st["note"]) == ("pending", "interrupted")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    later = toy_spec(seed=1)
    assert _ray_job({**make_job(later, store), "stop_file": str(stop_file)})["state"] == "stopped"
    assert store.status(later.run_id) is None
    time.sleep(0.2)  # the watch thread is done: nothing interrupts this process afterwards


# -- a stop that TensorBoard's writer cannot hold up ----------------------------------------


def test_a_run_stopped_mid_run_stops_within_the_grace_even_when_tensorboard_stalls(tmp_path, monkeypatch):
    # execute_job, stopped by a KeyboardInterrupt (a pool worker's SIGTERM, a Ray task's stop) with its
    # TensorBoard writer stalled: it records the run interrupted and returns in about a second,
    # well within the driver's grace before it SIGKILLs the worker.
    def stop_after_a_stall(self, step, metrics, prefix="train", _log=MetricsLogger.log):
        _log(self, step, metrics, prefix)
        if step == 20:
            stall_tensorboard(self)
            raise KeyboardInterrupt

    monkeypatch.setattr(MetricsLogger, "log", stop_after_a_stall)
    store = Store(tmp_path / "store")
    spec = toy_spec(seed=0)
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        execute_job(make_job(spec, store, capture=False))
    assert time.monotonic() - t0 < STOP_GRACE_S / 2
    st = store.status(spec.run_id)
    assert (st["state"], st["note"]) == ("pending", "interrupted")
    assert count_starts(store.run_dir(spec.run_id)) == 1
