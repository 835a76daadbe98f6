"""moma.learners: one registry of learners, read by get_learner, LEARNERS, the runner, the CLI and load."""

from __future__ import annotations

import io
import json
import sys
import zipfile
from importlib.metadata import EntryPoint

import pytest

import moma
from moma import learners
from moma.errors import ConfigError, DataError


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch):
    """Each test registers into a copy of the registry (the entry points read again)."""
    monkeypatch.setattr(learners, "_REGISTRY", dict(learners._REGISTRY))
    monkeypatch.setattr(learners, "_entry_points_read", False)


class Mine(moma.BC):
    """BC under another name."""

    name = "bc-mine"


def test_the_builtins_are_registered_by_path_and_imported_when_used():
    from moma.algorithms import LEARNERS

    assert learners.learner_names()[:8] == ["bc", "valuedice", "advil", "gail", "sqil", "adril", "dagger", "daequil"]
    assert LEARNERS["advil"] == ("moma.algorithms.advil", "AdVIL") and list(LEARNERS)[:8] == learners.learner_names()[:8]
    assert learners.learner_target("gail") == "moma.algorithms.gail:GAIL"
    assert moma.get_learner("bc") is moma.BC and learners._REGISTRY["bc"] is moma.BC  # imported once, then the class


def test_register_by_class_by_decorator_or_by_path():
    from moma.algorithms import LEARNERS
    from moma.experiments.registry import LEARNER_TRAINER, trainer_names, trainer_target

    assert moma.register_learner("bc-mine", Mine) is Mine
    assert moma.get_learner("bc-mine") is Mine and LEARNERS["bc-mine"] == (__name__, "Mine")
    assert trainer_target("bc-mine") == LEARNER_TRAINER and "bc-mine" in trainer_names()

    @moma.register_learner("bc-decorated")
    class Decorated(moma.BC):
        name = "bc-decorated"

    assert moma.get_learner("bc-decorated") is Decorated
    learners.register_learner("bc-path", f"{__name__}:ByPath")
    assert learners.learner_target("bc-path") == f"{__name__}:ByPath" and moma.get_learner("bc-path") is ByPath
    learners.unregister_learner("bc-mine")
    with pytest.raises(ConfigError, match="no learner named 'bc-mine'; known: bc, valuedice"):
        moma.get_learner("bc-mine")
    with pytest.raises(ConfigError, match="no trainer named 'bc-mine'"):
        trainer_target("bc-mine")


class ByPath(moma.BC):
    name = "bc-path"


def test_bad_registrations_are_refused():
    with pytest.raises(ConfigError, match="is named 'bc'; set Mine2.name = 'other'"):
        moma.register_learner("other", type("Mine2", (moma.BC,), {}))
    with pytest.raises(ConfigError, match="not a moma.training.Learner subclass"):
        moma.register_learner("dict", dict)
    with pytest.raises(ConfigError, match="non-empty word"):
        moma.register_learner("two words", Mine)
    with pytest.raises(ConfigError, match="expected a class or 'module:Class'"):
        moma.register_learner("bc-mine", "moma.algorithms.bc.BC")
    learners.register_learner("bc-path", f"{__name__}:Mine")  # a path is checked when it is used
    with pytest.raises(ConfigError, match="its class Mine is named 'bc-mine'"):
        moma.get_learner("bc-path")


def test_entry_points_are_listed_without_importing_and_loaded_when_used(monkeypatch):
    import importlib.metadata

    group = learners.ENTRY_POINT_GROUP
    eps = [EntryPoint("bc-installed", "tests_fake_pkg_installed:Learner", group), EntryPoint("bc", "elsewhere:BC", group)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: eps if group == learners.ENTRY_POINT_GROUP else [])
    names = learners.learner_names()
    assert names[-1] == "bc-installed" and names.count("bc") == 1  # a built-in's name is not taken over
    assert learners.learner_target("bc") == "moma.algorithms.bc:BC"
    assert "tests_fake_pkg_installed" not in sys.modules
    module = type(sys)("tests_fake_pkg_installed")
    module.Learner = type("Learner", (moma.BC,), {"name": "bc-installed", "__module__": "tests_fake_pkg_installed"})
    monkeypatch.setitem(sys.modules, "tests_fake_pkg_installed", module)
    assert moma.get_learner("bc-installed") is module.Learner


def test_load_takes_only_registered_classes(tmp_path, pendulum_file):
    learner = Mine("Pendulum-v1", demos=pendulum_file, config=moma.BC.Config(steps=2, log_every=1, progress=False), seed=0)
    path = learner.learn(2).save(tmp_path / "mine.zip")
    with pytest.raises(DataError, match=rf"names '{__name__}:Mine', not one of the registered learners"):
        moma.load_learner(path)
    moma.register_learner("bc-mine", Mine)
    assert type(moma.load_learner(path)) is Mine and moma.BC.load(path).step == 2
    # the file never decides what is imported: a path of its own choosing is refused, unimported
    data = io.BytesIO()
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(data, "w") as dst:
        for item in src.namelist():
            body = src.read(item)
            if item == "learner.json":
                meta = json.loads(body)
                meta["learner"], meta["name"] = "tests_never_imported_module:Evil", "bc-mine"
                body = json.dumps(meta).encode()
            dst.writestr(item, body)
    (tmp_path / "evil.zip").write_bytes(data.getvalue())
    with pytest.raises(DataError, match="'tests_never_imported_module:Evil', not one of the registered learners"):
        moma.load_learner(tmp_path / "evil.zip")
    assert "tests_never_imported_module" not in sys.modules


@pytest.fixture(scope="module")
def pendulum_file(tmp_path_factory):
    import numpy as np

    from moma.envs import make_env
    from moma.experts.base import CallableExpert

    env = make_env("Pendulum-v1")
    expert = CallableExpert(lambda obs: np.clip(-2 * obs[:, 2:3], -2, 2), env.observation_space, env.action_space)
    path = tmp_path_factory.mktemp("demos") / "demos.npz"
    moma.save_demos(moma.collect_demos(expert, "Pendulum-v1", n_trajectories=1, seed=0), path)
    return path


def test_moma_train_lists_registered_learners_and_builds_their_options_when_parsed(capsys):
    import moma.cli

    moma.register_learner("bc-mine", Mine)
    with pytest.raises(SystemExit):
        moma.cli.main(["train", "--help"])
    out = capsys.readouterr().out
    assert "bc-mine" in out and "BC under another name." in out and "advil" in out
    with pytest.raises(SystemExit):
        moma.cli.main(["train", "bc-mine", "--help"])
    out = capsys.readouterr().out
    assert "bc-mine config (moma.algorithms.bc.Config)" in out and "--batch-size" in out
