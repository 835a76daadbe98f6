"""The store survives a SIGKILL at any moment, and reads half-written runs without failing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import torch

from moma.experiments import RunSpec, Store
from moma.experiments.store import effective_state
from moma.logging import read_metrics

from .helpers import toy_spec

# A process that rewrites a status file (with a large payload) and a checkpoint as fast as it can,
# through the same code the runner uses, printing "ready" once both exist.
_WRITER = textwrap.dedent(
    """
    import os, socket, sys
    import torch
    from moma.experiments import Store
    from moma.experiments.context import RunContext
    from moma.logging import MetricsLogger
    from moma.experiments.spec import RunSpec
    import logging
    spec = RunSpec("toy", "toy-env", seed=0)
    store = Store(sys.argv[1])
    run_dir = store.add(spec)
    logger = MetricsLogger(run_dir, fresh=True, tensorboard=False)
    ctx = RunContext(spec, run_dir, logger, logging.getLogger("w"), None)
    i = 0
    while True:
        store.update_status(spec.run_id, state="running", host=socket.gethostname(), pid=os.getpid(),
                            i=i, payload="x" * 200_000)
        ctx.save_checkpoint({"i": i, "w": torch.full((50_000,), float(i))})
        logger.log(i, {"loss": float(i)})
        if i == 3:
            print("ready", flush=True)
        i += 1
    """
)


def test_sigkill_mid_write_leaves_old_or_new_files_never_half(tmp_path):
    root = tmp_path / "store"
    for delay in (0.05, 0.27):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(root)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert proc.returncode == -signal.SIGKILL
        run_dir = root / "runs" / RunSpec("toy", "toy-env", seed=0).run_id
        st = json.loads((run_dir / "status.json").read_text())  # whole JSON, not a torn file
        assert st["payload"] == "x" * 200_000 and st["i"] >= 3
        ckpt = torch.load(run_dir / "checkpoint.pt", weights_only=False)
        i = ckpt["state"]["i"]
        assert torch.equal(ckpt["state"]["w"], torch.full((50_000,), float(i)))
        assert abs(i - st["i"]) <= 1
        # The killed process is gone, so the store reads the run as interrupted, not running.
        assert effective_state(st) == "interrupted"
        # Every metrics line but perhaps a torn last one parses; the reader skips the torn one.
        rows = read_metrics(run_dir)
        assert [r["step"] for r in rows] == list(range(len(rows)))
        assert len(rows) >= ckpt["logger"]["jsonl_rows"]
    # The temporaries of the killed checkpoint writes go at the run's next start.
    from moma.training.run import RunFolder

    folder = RunFolder.open(run_dir)
    assert folder.resumed and not list(run_dir.glob(".checkpoint.pt.*.tmp"))
    folder.close()


def test_records_skip_half_written_run_folders(tmp_path):
    store = Store(tmp_path)
    good = toy_spec(seed=0)
    store.add(good)
    (store.runs_dir / "empty-run").mkdir()  # a folder made by a killed worker before its spec
    torn = store.runs_dir / "torn-run"
    torn.mkdir()
    (torn / "spec.json").write_text('{"algorithm": "toy", "env"')  # cannot happen via atomic writes
    (torn / "status.json").write_text("{}")
    done = toy_spec(seed=1)
    store.add(done)
    store.update_status(done.run_id, state="complete")  # says complete, final.json not there yet
    recs = {r.run_id: r for r in store.records()}
    assert set(recs) == {good.run_id, done.run_id}
    assert recs[good.run_id].state == "pending"
    assert recs[done.run_id].final is None  # the report treats it as not yet readable
