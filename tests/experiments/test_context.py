"""RunContext.config on a resume: a default changed since the run started is refused."""

from __future__ import annotations

import dataclasses
import json
import logging

import pytest

from moma.errors import ConfigError
from moma.experiments import RunSpec
from moma.experiments.context import RunContext
from moma.logging import MetricsLogger


@dataclasses.dataclass(frozen=True)
class Cfg:
    lr: float = 1e-3
    hidden: tuple[int, ...] = (8, 8)
    restart_every: int | None = None


def context(run_dir, resumed: bool) -> RunContext:
    logger = MetricsLogger(run_dir, fresh=True, tensorboard=False)
    checkpoint = {"evals": 0, "state": None} if resumed else None
    return RunContext(RunSpec("toy", "Pendulum-v1"), run_dir, logger, logging.getLogger("test-context"), checkpoint)


def started_with(run_dir, **config) -> None:
    (run_dir / "config.json").write_text(json.dumps({"spec": {}, "config": config}))


def test_a_resume_with_the_config_it_started_with_goes_on(tmp_path):
    started_with(tmp_path, lr=1e-3, hidden=[8, 8], restart_every=None)  # tuples are stored as lists
    ctx = context(tmp_path, resumed=True)
    assert ctx.config(Cfg()) == Cfg()
    ctx.logger.close()


def test_a_changed_default_is_refused_on_resume_and_named(tmp_path):
    started_with(tmp_path, lr=1e-3, hidden=[8, 8], restart_every=1250)
    ctx = context(tmp_path, resumed=True)
    with pytest.raises(ConfigError, match=r"restart_every: 1250 then, None now"):
        ctx.config(Cfg())
    assert json.loads((tmp_path / "config.json").read_text())["config"]["restart_every"] == 1250  # left as it was
    ctx.logger.close()


def test_a_new_field_takes_its_default_with_a_warning(tmp_path, caplog):
    started_with(tmp_path, lr=1e-3, hidden=[8, 8])
    ctx = context(tmp_path, resumed=True)
    with caplog.at_level(logging.WARNING, logger="test-context"):
        ctx.config(Cfg())
    assert "restart_every=None" in caplog.text
    ctx.logger.close()


def test_a_fresh_start_overwrites_an_old_config(tmp_path):
    started_with(tmp_path, lr=0.5)
    ctx = context(tmp_path, resumed=False)
    ctx.config(Cfg())
    assert json.loads((tmp_path / "config.json").read_text())["config"]["lr"] == 1e-3
    ctx.logger.close()


def test_values_compare_as_the_file_stores_them(tmp_path):
    import numpy as np

    started_with(tmp_path, lr=1e-3, hidden=[8, 8], restart_every=1250)
    ctx = context(tmp_path, resumed=True)
    assert ctx.config(Cfg(restart_every=np.int64(1250))).restart_every == 1250  # a numpy scalar is stored as 1250
    ctx.logger.close()
