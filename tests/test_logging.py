"""One metrics stream per run: CSV, JSON lines and TensorBoard, shared with SB3, safe to resume."""

from __future__ import annotations

import csv
import json
import time

import pytest

from moma.logging import STOPPING_CLOSE_S, MetricsLogger, read_metrics

from .experiments.helpers import stall_tensorboard


def _csv(path):
    with open(path / "metrics.csv") as handle:
        return list(csv.DictReader(handle))


def test_log_writes_prefixed_metrics_to_every_format(tmp_path):
    with MetricsLogger(tmp_path) as logger:
        logger.log(1, {"pi_loss": 0.5, "f_loss": -0.25})
        logger.log(2, {"eval/return": 12.0}, prefix="train")
        logger.log(3, {"return": 13.0}, prefix="eval")
        logger.log(4, {})  # nothing to write
    rows = read_metrics(tmp_path)
    assert [r["step"] for r in rows] == [1, 2, 3]
    assert rows[0]["train/pi_loss"] == 0.5 and rows[0]["train/f_loss"] == -0.25
    assert rows[1]["eval/return"] == 12.0 and rows[2]["eval/return"] == 13.0
    table = _csv(tmp_path)
    assert [(r["step"], r["key"], float(r["value"])) for r in table] == [
        ("1", "train/pi_loss", 0.5), ("1", "train/f_loss", -0.25),
        ("2", "eval/return", 12.0), ("3", "eval/return", 13.0),
    ]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("train/pi_loss")] == [(1, 0.5)]
    assert [e.step for e in events.Scalars("eval/return")] == [2, 3]


def test_unknown_prefixes_are_refused(tmp_path):
    with MetricsLogger(tmp_path, tensorboard=False) as logger:
        with pytest.raises(ValueError, match="prefix 'debug'"):
            logger.log(0, {"debug/x": 1.0})
        with pytest.raises(ValueError):
            logger.log(0, {"x": 1.0}, prefix="misc")


def test_nan_is_null_in_json_lines(tmp_path):
    with MetricsLogger(tmp_path, tensorboard=False) as logger:
        logger.log(0, {"loss": float("nan")})
    assert json.loads((tmp_path / "metrics.jsonl").read_text())["train/loss"] is None
    assert _csv(tmp_path)[0]["value"] == "nan"


def test_resume_cuts_back_to_the_checkpoint_and_a_torn_line(tmp_path):
    logger = MetricsLogger(tmp_path, tensorboard=False)
    for step in range(3):
        logger.log(step, {"loss": float(step), "lr": 0.1})
    saved = logger.state()
    for step in range(3, 5):  # logged after the checkpoint: lost with the process
        logger.log(step, {"loss": float(step), "lr": 0.1})
    logger.close()
    with open(tmp_path / "metrics.jsonl", "a") as handle:
        handle.write('{"step": 5, "train/lo')  # killed mid-line
    assert [r["step"] for r in read_metrics(tmp_path)] == [0, 1, 2, 3, 4]  # readers skip the torn line
    with MetricsLogger(tmp_path, resume=saved, tensorboard=False) as logger:
        assert logger.last_step == 2
        logger.log(3, {"loss": 30.0})
    assert [r["step"] for r in read_metrics(tmp_path)] == [0, 1, 2, 3]
    assert read_metrics(tmp_path)[-1]["train/loss"] == 30.0
    assert [r["step"] for r in _csv(tmp_path)] == ["0", "0", "1", "1", "2", "2", "3"]


def test_append_mode_drops_only_a_torn_last_line(tmp_path):
    with MetricsLogger(tmp_path, tensorboard=False) as logger:
        logger.log(0, {"loss": 1.0})
    with open(tmp_path / "metrics.jsonl", "a") as handle:
        handle.write('{"step": 1')
    with MetricsLogger(tmp_path, tensorboard=False) as logger:
        assert logger.last_step == 0
        logger.log(1, {"loss": 2.0})
    assert [r["train/loss"] for r in read_metrics(tmp_path)] == [1.0, 2.0]
    with MetricsLogger(tmp_path, fresh=True, tensorboard=False) as logger:
        logger.log(0, {"loss": 3.0})
    assert [r["train/loss"] for r in read_metrics(tmp_path)] == [3.0]


def test_an_sb3_learner_logs_into_the_same_stream(tmp_path):
    import numpy as np

    with MetricsLogger(tmp_path, tensorboard=False) as logger:
        logger.log(0, {"pi_loss": 1.0})
        sb3 = logger.sb3_logger()
        sb3.record("rollout/ep_rew_mean", np.float32(7.5))
        sb3.record("train/n_updates", 4)
        sb3.record("time/fps", 120)
        sb3.record("custom", 2.0)
        sb3.record("train/note", "text is left out")
        sb3.dump(step=256)
    rows = read_metrics(tmp_path)
    assert rows[0] == {"step": 0, "time": rows[0]["time"], "train/pi_loss": 1.0}
    assert rows[1]["step"] == 256
    assert {k: v for k, v in rows[1].items() if k not in ("step", "time")} == {
        "rollout/ep_rew_mean": 7.5, "train/n_updates": 4.0, "time/fps": 120.0, "train/custom": 2.0,
    }


def test_a_stopping_run_closes_its_logger_promptly_even_when_tensorboard_stalls(tmp_path, caplog):
    logger = MetricsLogger(tmp_path)
    logger.log(1, {"pi_loss": 0.5})
    stall_tensorboard(logger)
    logger.log(2, {"pi_loss": 0.25})
    t0 = time.monotonic()
    with caplog.at_level("WARNING", logger="moma.logging"):
        logger.close(timeout=STOPPING_CLOSE_S)
    assert time.monotonic() - t0 < STOPPING_CLOSE_S + 1.0  # not the writer's 30 s
    assert "did not close within" in caplog.text
    assert [r["step"] for r in read_metrics(tmp_path)] == [1, 2]  # the files have every row
    assert logger._jsonl.closed and logger._csv.closed
