"""One vocabulary: every Config field is a name of moma.config.VOCABULARY, each concept has one name;
a replaced name is refused in code with its new name, and read under the new name from saved files."""

from __future__ import annotations

import dataclasses
import json
import logging
import zipfile

import numpy as np
import pytest
import torch

import moma
from moma.algorithms import LEARNERS, get_learner
from moma.config import VOCABULARY, config_from_json, related_names, renamed, replace_checked
from moma.errors import ConfigError
from moma.training.run import RunFolder


def fields_by_learner() -> dict[str, list[str]]:
    return {name: [f.name for f in dataclasses.fields(get_learner(name).Config)] for name in LEARNERS}


def test_the_table_gives_each_name_one_meaning():
    replaced = [old for term in VOCABULARY.values() for old in term.replaces]
    assert len(replaced) == len(set(replaced)), "a replaced name points to two new names"
    for old in replaced:
        learner, _, bare = old.rpartition(".")
        assert not learner or learner in LEARNERS, old
        # an unqualified old name is gone everywhere: it cannot also be a current name
        assert learner or bare not in VOCABULARY, f"{old} is both replaced and current"
    assert all(term.meaning for term in VOCABULARY.values())


def test_every_field_of_every_config_is_in_the_table():
    unknown = sorted(f"{learner}.{name}" for learner, names in fields_by_learner().items() for name in names
                     if name not in VOCABULARY and renamed(name, learner) is None)
    assert not unknown, f"add these to moma.config.VOCABULARY: {unknown}"


def test_no_config_uses_a_replaced_name():
    old = sorted(f"{learner}.{name} -> {renamed(name, learner)}" for learner, names in fields_by_learner().items()
                 for name in names if renamed(name, learner) is not None)
    assert not old, old


def test_renamed_and_related_names_by_hand():
    assert renamed("total_timesteps") == "steps" and renamed("eval_freq") == "eval_every"
    assert renamed("learning_rate") == "lr" and renamed("discrete_hidden") == "hidden_discrete"
    assert renamed("n_trajs") == "n_trajectories"
    assert renamed("steps") is None and renamed("steps", "bc") is None  # BC's steps are its run's length
    assert renamed("steps", "dagger") == "updates_per_round"  # DAgger's are per round: another concept
    assert related_names("steps") == ["steps", "total_timesteps"]
    assert related_names("learning_rate", "bc") == ["lr", "learning_rate", "lr_pi"]
    assert related_names("steps", "dagger")[0] == "updates_per_round"
    assert related_names("no_such_name") == []


# -- names replaced since a file was saved, or used in code ----------------------------------------


def test_a_saved_config_under_replaced_names_is_read_under_the_new_ones():
    adril = config_from_json(get_learner("adril").Config, {"total_timesteps": 600, "eval_freq": 300, "learning_rate": 1e-3,
                                                           "f_update_freq": 200, "dqn_learning_rate": 5e-4, "discrete_hidden": [8]})
    assert (adril.steps, adril.eval_every, adril.lr, adril.f_update_every, adril.dqn_lr, adril.hidden_discrete) == \
        (600, 300, 1e-3, 200, 5e-4, (8,))
    dagger = config_from_json(get_learner("dagger").Config, {"steps": 50, "loss": "mse", "rounds": 3})
    assert (dagger.updates_per_round, dagger.bc_loss, dagger.rounds) == (50, "mse", 3)
    bc = config_from_json(get_learner("bc").Config, {"steps": 50, "loss": "gaussian"})  # BC's steps are current
    assert (bc.steps, bc.bc_loss) == (50, "gaussian")
    daequil = config_from_json(get_learner("daequil").Config, {"pi_steps": 7, "f_steps": 3, "f_lr": 0.1, "bc_scale": 0.5,
                                                               "discriminator_obs": "learner", "first_round_steps": 9})
    assert (daequil.updates_per_round, daequil.f_updates_per_round, daequil.lr_f, daequil.bc_weight, daequil.f_obs,
            daequil.first_round_updates) == (7, 3, 0.1, 0.5, "learner", 9)
    gail = config_from_json(get_learner("gail").Config, {"disc_updates_per_round": 4, "disc_hidden": [16], "disc_learning_rate": 0.01})
    assert (gail.f_updates_per_round, gail.f_hidden, gail.lr_f) == (4, (16,), 0.01)
    advil = config_from_json(get_learner("advil").Config, {"lr_pi": 0.002, "grad_target": 0.3})
    assert (advil.lr, advil.gp_target) == (0.002, 0.3)


def test_a_saved_config_with_an_old_and_its_new_name_is_refused():
    with pytest.raises(ConfigError, match=r"^saved: bc's Config has no field loss \(loss is now bc_loss\)$"):
        config_from_json(get_learner("bc").Config, {"loss": "mse", "bc_loss": "gaussian"}, where="saved")


def test_code_that_uses_a_replaced_name_is_refused_with_the_new_one():
    with pytest.raises(ConfigError, match=r"has no field eval_freq, total_timesteps \(eval_freq is now eval_every; "
                                          r"total_timesteps is now steps\)$"):
        replace_checked(get_learner("adril").Config(), {"total_timesteps": 600, "eval_freq": 300})
    with pytest.raises(ConfigError, match=r"has no field steps \(steps is now updates_per_round\)$"):
        get_learner("dagger").config_for("CartPole-v1", steps=5)
    with pytest.raises(ConfigError, match=r"^collect_demos: n_trajs= is now n_trajectories=$"):
        moma.collect_demos(lambda obs: obs[:, 0] > 0, "CartPole-v1", n_trajs=2)


def _tiny_demos():
    return moma.collect_demos(lambda obs: np.clip(-2.0 * obs[:, :1], -2.0, 2.0), "Pendulum-v1", n_trajectories=2, seed=0)


def _tiny_bc(demos):
    return moma.BC("Pendulum-v1", demos=demos, config=moma.BC.Config(steps=40, hidden=(8, 8), bc_loss="gaussian",
                                                                     eval_episodes=1, log_every=10, progress=False), seed=0)


def test_a_saved_learner_under_replaced_names_loads(tmp_path):
    learner = _tiny_bc(_tiny_demos()).learn(20)
    path = learner.save(tmp_path / "bc.zip")
    old = tmp_path / "old.zip"  # the same file as an earlier moma wrote it: "loss", not "bc_loss"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(old, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "learner.json":
                meta = json.loads(data)
                meta["config"]["loss"] = meta["config"].pop("bc_loss")
                data = json.dumps(meta).encode()
            dst.writestr(item, data)
    loaded = moma.BC.load(old)
    assert loaded.config == learner.config and loaded.config.bc_loss == "gaussian" and loaded.step == 20
    for a, b in zip(loaded.policy.state_dict().values(), learner.policy.state_dict().values()):
        assert torch.equal(a, b)


class _StopAt(moma.Callback):
    """Fails the run at its first point at or past ``step`` (a crash after a checkpoint)."""

    def __init__(self, step: int):
        self.step = step

    def on_point(self, learner, step, metrics):
        if step >= self.step:
            raise RuntimeError("stopped")


def test_a_run_started_under_replaced_names_resumes_and_is_written_under_the_new_ones(tmp_path):
    demos, run_dir = _tiny_demos(), tmp_path / "run"
    with pytest.raises(RuntimeError, match="stopped"):
        moma.train(_tiny_bc(demos), run_dir=run_dir, checkpoint_every=20, callbacks=[_StopAt(30)])
    config_file = run_dir / "config.json"
    saved = json.loads(config_file.read_text())
    saved["config"]["loss"] = saved["config"].pop("bc_loss")  # as an earlier moma wrote it
    config_file.write_text(json.dumps(saved))

    changed = json.loads(json.dumps(saved))
    changed["config"]["loss"] = "mse"  # started with another value: refused under the new name
    config_file.write_text(json.dumps(changed))
    with pytest.raises(ConfigError, match=r"bc_loss: 'mse' then, 'gaussian' now"):
        moma.train(_tiny_bc(demos), run_dir=run_dir)

    config_file.write_text(json.dumps(saved))
    result = moma.train(_tiny_bc(demos), run_dir=run_dir)
    assert result.learner.step == 40 and json.loads((run_dir / "record.json").read_text())["resumed"] is True
    written = json.loads(config_file.read_text())["config"]
    assert written["bc_loss"] == "gaussian" and "loss" not in written


def test_a_runner_store_compares_a_learners_own_replaced_name_under_its_new_one(tmp_path):
    """The runner's folder names its learner before it writes the config: DAgger's old ``steps``
    (its own replaced name, not BC's current one) is compared as ``updates_per_round``."""
    (tmp_path / "config.json").write_text(json.dumps({"config": {"steps": 50, "loss": "auto", "rounds": 3}}))
    folder = RunFolder(tmp_path, logger=None, log=logging.getLogger("test"), checkpoint={"evals": 0, "state": None, "logger": {}})
    folder.describe_run(algorithm="dagger")
    with pytest.raises(ConfigError, match=r"updates_per_round: 50 then, 60 now"):
        folder.write_config({"updates_per_round": 60, "bc_loss": "auto", "rounds": 3})
    folder.write_config({"updates_per_round": 50, "bc_loss": "auto", "rounds": 3})
    assert json.loads((tmp_path / "config.json").read_text())["config"] == {"updates_per_round": 50, "bc_loss": "auto", "rounds": 3}
