"""One owner of a run folder: one lock (beside the folder, for Python and the CLI alike, taken
before an overwrite removes anything), litter of killed writes cleaned at the next start, and one
clear line for damaged run files and odd folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

import moma
from moma.errors import ConfigError, DataError
from moma.experiments import Store
from moma.experiments.jobs import execute_job, make_job
from moma.training.run import RunBusy, RunFolder, RunLock, remove_temporaries

from .experiments.helpers import toy_spec

# Another process holding a run folder's lock as a run does (RunFolder.open takes it first), until
# its stdin closes; it changes nothing in the folder, so that a test sees what the refused one did.
_HOLDER = textwrap.dedent(
    """
    import sys
    from moma.training.run import RunLock
    lock = RunLock(sys.argv[1])
    assert lock.acquire()
    print("ready", flush=True)
    sys.stdin.read()
    lock.release()
    """
)


@contextmanager
def held(run_dir: Path):
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(run_dir)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        yield proc.pid
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)


def _can_lock_elsewhere(run_dir: Path) -> bool:
    code = "import sys; from moma.training.run import RunLock; sys.exit(0 if RunLock(sys.argv[1]).acquire() else 3)"
    return subprocess.run([sys.executable, "-c", code, str(run_dir)]).returncode == 0


@pytest.fixture(scope="module")
def demos(pendulum_demos):
    return pendulum_demos


def bc(demos):
    return moma.BC("Pendulum-v1", demos=demos, config=moma.BC.Config(steps=40, hidden=(8, 8), eval_episodes=1, log_every=10), seed=0)


def _listing(run_dir: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(run_dir.iterdir())}


# -- one lock --------------------------------------------------------------------------------------


def test_moma_train_is_refused_while_another_process_holds_the_folder(tmp_path, demos):
    run_dir = tmp_path / "run"
    moma.train(bc(demos), 40, run_dir, eval_every=20, verbose=False)
    with held(run_dir) as pid:
        before = _listing(run_dir)
        for resume in (True, False):  # resume=False, Python's start over, is refused alike
            with pytest.raises(RunBusy, match=rf"{run_dir}: another process \(pid {pid}\) is running this run; nothing was changed"):
                moma.train(bc(demos), 40, run_dir, eval_every=20, verbose=False, resume=resume)
        assert _listing(run_dir) == before
    # released with its process: the next run trains
    assert moma.train(bc(demos), 40, run_dir, eval_every=20, verbose=False).evals


def test_the_lock_lives_beside_the_folder_and_outlives_its_contents(tmp_path):
    run_dir = tmp_path / "run"
    folder = RunFolder.open(run_dir)
    assert RunLock(run_dir).path == tmp_path / ".run.lock" and not list(run_dir.glob("*.lock"))
    assert (tmp_path / ".run.lock").read_text().strip() == str(os.getpid())
    for path in run_dir.iterdir():
        path.unlink()
    assert not _can_lock_elsewhere(run_dir)  # the folder emptied: still held
    folder.close()
    assert _can_lock_elsewhere(run_dir)


def test_a_link_in_the_locks_place_is_refused(tmp_path):
    (tmp_path / "elsewhere").write_text("keep")
    os.symlink(tmp_path / "elsewhere", tmp_path / ".run.lock")
    with pytest.raises(ConfigError, match=r"\.run\.lock: the lock of run folder .* is a symbolic link; remove it"):
        RunFolder.open(tmp_path / "run")
    assert (tmp_path / "elsewhere").read_text() == "keep"


def test_the_runner_takes_the_same_lock(tmp_path):
    store = Store(tmp_path / "store")
    spec = toy_spec()
    with held(store.run_dir(spec.run_id)) as pid:
        outcome = execute_job(make_job(spec, store, capture=False, overwrite=True))
    assert outcome["state"] == "busy" and f"pid {pid}" in outcome["error"]
    assert not (store.run_dir(spec.run_id) / "status.json").exists()  # nothing written, nothing removed


def test_a_fresh_start_drops_an_earlier_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    folder = RunFolder.open(run_dir)
    folder.logger.log(1, {"loss": 1.0})
    folder.save_checkpoint({"step": 1})
    folder.close()
    folder = RunFolder.open(run_dir, resume=False)  # emptied metrics: the old checkpoint must not resume a later start
    assert not folder.resumed and not (run_dir / "checkpoint.pt").exists()
    folder.close()
    folder = RunFolder.open(run_dir)
    assert not folder.resumed
    folder.close()


# -- temporaries of killed writes -----------------------------------------------------------------


def test_temporaries_of_killed_writes_go_at_the_next_start(tmp_path):
    run_dir = tmp_path / "run"
    folder = RunFolder.open(run_dir)
    folder.save_checkpoint({"step": 3})
    folder.close()
    litter = [".checkpoint.pt.k2j4x.tmp", ".checkpoint.pt.9a8b7.tmp", ".config.json.a1b2.tmp", ".policy.zip.tmp.zip",
              ".record.json.zz.tmp"]
    for name in [*litter, ".status.json.q1.tmp", "notes.tmp"]:
        (run_dir / name).write_bytes(b"half")
    folder = RunFolder.open(run_dir)
    assert folder.resumed and folder.load_checkpoint() == {"step": 3}
    left = {p.name for p in run_dir.iterdir()}
    assert not left & set(litter)
    assert {".status.json.q1.tmp", "notes.tmp"} <= left  # not the owner's files: left alone
    folder.close()
    assert remove_temporaries(run_dir, ("checkpoint.pt",)) == []


def test_the_runner_cleans_its_own_temporaries_too(tmp_path):
    store = Store(tmp_path / "store")
    spec = toy_spec()
    run_dir = store.add(spec)
    (run_dir / ".final.json.x1.tmp").write_bytes(b"half")
    (run_dir / ".checkpoint.pt.x2.tmp").write_bytes(b"half")
    assert execute_job(make_job(spec, store, capture=False))["state"] == "complete"
    assert not list(run_dir.glob(".*.tmp"))


# -- damaged run files and odd folders -------------------------------------------------------------


@pytest.mark.parametrize("text, said", [("[1, 2]", "holds a JSON list, not a run's config"),
                                        ('{"config": {"steps": 6', "truncated or corrupt JSON")])
def test_a_damaged_config_json_on_resume_is_one_line_naming_it(tmp_path, text, said):
    store = Store(tmp_path / "store")
    spec = toy_spec(seed=7, fail_once_at_step=50)  # fails after its checkpoint at 40
    assert execute_job(make_job(spec, store, capture=False))["state"] == "failed"
    config = store.run_dir(spec.run_id) / "config.json"
    config.write_text(text)
    outcome = execute_job(make_job(spec, store, capture=False))
    assert outcome["state"] == "failed"
    assert outcome["error"].startswith(f"DataError: {config}: {said}")
    assert "start the run over" in outcome["error"] and "\n" not in outcome["error"]
    # and from Python, as RunFolder reads it
    folder = RunFolder(config.parent, logger=None, log=None, checkpoint={"evals": 0, "state": None, "logger": {}})
    with pytest.raises(DataError, match="config.json"):
        folder.write_config({"steps": 60})


def test_train_into_a_file_is_one_line(tmp_path, demos):
    path = tmp_path / "run"
    path.write_text("not a folder")
    with pytest.raises(ConfigError, match=rf"^{path}: is a file, not a folder; a run writes into a folder of its own"):
        moma.train(bc(demos), 40, path, verbose=False)
    with pytest.raises(ConfigError, match=r"a part of this path is a file"):
        moma.train(bc(demos), 40, path / "inside", verbose=False)
    assert path.read_text() == "not a folder"


def test_a_dangling_link_as_run_folder_is_one_line(tmp_path, demos):
    link = tmp_path / "run"
    os.symlink(tmp_path / "gone", link)
    with pytest.raises(ConfigError, match=r"is a symbolic link to .*gone', which does not exist; remove the link"):
        moma.train(bc(demos), 40, link, verbose=False)


def _cli_bc(demos_file: Path, out: Path) -> list[str]:
    return ["train", "bc", "--env", "Pendulum-v1", "--demos", str(demos_file), "--steps", "40", "--log-every", "10",
            "--eval-episodes", "1", "--hidden", "8,8", "--out", str(out)]


@pytest.fixture
def demos_file(tmp_path, demos) -> Path:
    from moma.data import save_demos

    return save_demos(demos, tmp_path / "demos.npz")


def test_overwrite_of_a_linked_or_dangling_run_folder_is_one_line_and_removes_nothing(tmp_path, demos_file, capsys):
    from moma.cli import main

    store = Store(tmp_path / "store")
    cmd = _cli_bc(demos_file, store.root)
    assert main(cmd) == 0
    (run_id,) = store.run_ids()
    run_dir = store.run_dir(run_id)
    real = run_dir.rename(tmp_path / "real")
    os.symlink(real, run_dir)
    before = _listing(real)
    capsys.readouterr()
    assert main(cmd + ["--overwrite"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (f"moma: error: ConfigError: {run_dir}: is a symbolic link to {str(real)!r}; overwriting does not "
                      "empty a folder through a link: give the folder it names, or remove the link")
    assert _listing(real) == before
    assert main(cmd) == 0  # without --overwrite the link is followed: complete, skipped
    real.rename(tmp_path / "moved")  # now the link dangles
    assert main(cmd + ["--overwrite"]) == 1
    assert "which does not exist; remove the link, or create the folder it names" in capsys.readouterr().err


def test_cli_overwrite_is_refused_while_another_process_holds_the_run(tmp_path, demos_file, capsys):
    from moma.cli import main

    store = Store(tmp_path / "store")
    cmd = _cli_bc(demos_file, store.root)
    assert main(cmd) == 0
    (run_id,) = store.run_ids()
    run_dir = store.run_dir(run_id)
    before = _listing(run_dir)
    capsys.readouterr()
    with held(run_dir) as pid:
        assert main(cmd + ["--overwrite"]) == 1
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 2 and err[0].startswith(f"moma: error: ConfigError: bc: run {run_id}: {run_dir}: another "
                                                   f"process (pid {pid}) is running this run; nothing was changed")
        assert main(cmd) == 1  # and without it
    assert _listing(run_dir) == before
    assert json.loads((run_dir / "status.json").read_text())["state"] == "complete"
    assert main(cmd + ["--overwrite"]) == 0  # free again: starts over
    assert json.loads((run_dir / "status.json").read_text())["starts"] == 1


def test_a_run_log_that_cannot_be_written_is_said_once_in_one_line(tmp_path, capsys):
    import errno

    from moma.experiments.jobs import _run_log

    log = _run_log(tmp_path, "full-disk")
    (handler,) = log.handlers

    def full(text):
        raise OSError(errno.ENOSPC, "No space left on device")

    handler.stream.write = full
    for i in range(3):
        log.info("line %d", i)
    err = capsys.readouterr().err
    assert err == f"moma: cannot write {tmp_path / 'log.txt'} (No space left on device); the run's log stops here\n"
    log.removeHandler(handler)
    handler.close()
