"""moma.testing.check_learner: every built-in learner keeps the contract, and a broken one is caught."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import moma
from moma.errors import DataError
from moma.testing import LearnerCheckFailed, check_learner, first_difference


def tiny(cls, **concepts):
    """``cls.Config`` with each concept of ``moma.config.VOCABULARY`` set under the name the Config
    has for it (its one name, or a name it replaces), so that these tests read the same before and
    after a rename."""
    from moma.config import VOCABULARY

    names = {f.name for f in dataclasses.fields(cls.Config)}
    values = {}
    for concept, value in concepts.items():
        term = VOCABULARY.get(concept)
        old = [o.rpartition(".")[2] for o in (term.replaces if term else ()) if "." not in o or o.startswith(f"{cls.name}.")]
        found = [n for n in (concept, *old) if n in names]
        assert found, f"{cls.name}'s Config has no field for {concept}"
        values[found[0]] = value
    return cls.Config(**values)


OFFLINE = dict(steps=100, log_every=50, checkpoint_every=50, eval_episodes=1, progress=False, batch_size=32, hidden=(32, 32))
SAC = dict(steps=200, eval_every=100, eval_episodes=1, train_freq=8, gradient_steps=2, batch_size=32, buffer_size=1_000,
           learning_starts=50, hidden=(32, 32))
CASES = {
    "BC": ("Pendulum-v1", OFFLINE),
    "ValueDICE": ("Pendulum-v1", OFFLINE),
    "AdVIL": ("Pendulum-v1", OFFLINE),
    "GAIL": ("Pendulum-v1", dict(steps=128, n_envs=1, n_steps=64, eval_every=64, eval_episodes=1, batch_size=32, hidden=(32, 32))),
    "SQIL": ("Pendulum-v1", SAC),
    "AdRIL": ("Pendulum-v1", dict(SAC, f_update_every=60, restart_every=100)),
    "DAgger": ("CartPole-v1", dict(rounds=2, trajs_per_round=1, updates_per_round=50, eval_episodes=1)),
    "DAeQuIL": ("CartPole-v1", dict(rounds=2, trajs_per_round=1, updates_per_round=30, f_updates_per_round=20, eval_episodes=1)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_every_builtin_learner_passes_check_learner(name, pendulum_demos, cartpole_expert_dir, tmp_path):
    torch.set_num_threads(1)
    env, settings = CASES[name]
    cls = getattr(moma, name)
    inputs = {"demos": pendulum_demos} if "demos" in cls.needs else {"expert": moma.load_expert(cartpole_expert_dir, env)}
    report = check_learner(cls, env, **inputs, config=tiny(cls, **settings), workdir=tmp_path)
    assert report["points"] >= 2 and 0 < report["checkpoint_every"] < report["steps"]


@pytest.fixture
def registered():
    """Register test learners; forget them after."""
    names = []

    def register(cls):
        moma.register_learner(cls.name, cls)
        names.append(cls.name)
        return cls

    yield register
    for name in names:
        moma.learners.unregister_learner(name)


BC_TINY = {k: v for k, v in OFFLINE.items() if k != "hidden"}


class Forgetful(moma.BC):
    """BC whose load_state_dict forgets to restore its minibatch generators."""

    name = "bc-forgetful"

    def load_state_dict(self, state):
        kept = self.core.random.state_dict()
        super().load_state_dict(state)
        self.core.random.load_state_dict(kept)


class Chatty(moma.BC):
    """BC that reports, at the end of each learn, a number that is not part of its learning."""

    name = "bc-chatty"
    calls = 0

    def _learn(self, n, callbacks, progress):
        super()._learn(n, callbacks, progress)
        type(self).calls += 1
        callbacks.on_point(self, self.step, {"calls": float(type(self).calls)})


def test_check_learner_names_what_a_learner_breaks(pendulum_demos, registered, tmp_path):
    demos = pendulum_demos
    with pytest.raises(LearnerCheckFailed, match=r"^save and load: the loaded learner's state differs at state\['core'\]\['random'\]"):
        check_learner(registered(Forgetful), "Pendulum-v1", demos=demos, config=moma.BC.Config(**BC_TINY), workdir=tmp_path / "f")
    with pytest.raises(LearnerCheckFailed, match="^metrics: a callback of learn saw"):
        check_learner(registered(Chatty), "Pendulum-v1", demos=demos, config=moma.BC.Config(**BC_TINY), workdir=tmp_path / "c")
    with pytest.raises(LearnerCheckFailed, match="^smoke: steps must be positive"):
        check_learner(moma.BC, "Pendulum-v1", demos=demos, config=moma.BC.Config(**BC_TINY), steps=0, workdir=tmp_path / "z")
    # an unregistered class cannot be loaded back: the check says so (the registry is load's allowlist)
    with pytest.raises(DataError, match="not one of the registered learners"):
        check_learner(type("Unlisted", (moma.BC,), {"name": "bc-unlisted"}), "Pendulum-v1", demos=demos,
                      config=moma.BC.Config(**BC_TINY), workdir=tmp_path / "u")


def test_first_difference_says_where():
    a = {"w": [torch.zeros(2), np.ones(3)], "n": 1, "x": float("nan")}
    assert first_difference(a, {"w": [torch.zeros(2), np.ones(3)], "n": 1, "x": float("nan")}) is None
    assert first_difference(a, {"w": [torch.zeros(2), np.array([1.0, 2.0, 1.0])], "n": 1, "x": float("nan")}) == \
        "state['w'][1]: values differ (largest gap 1)"
    assert first_difference(a, {"w": [torch.zeros(2)], "n": 1, "x": 0.0}) == "state['w']: lengths 2 vs 1"
    assert first_difference(a, {"w": a["w"], "n": 2, "x": float("nan")}) == "state['n']: 1 vs 2"
    assert first_difference({"a": 1}, {"b": 1}) == "state: keys ['a', 'b'] in one only"
    assert first_difference(torch.zeros(2), torch.zeros(3)).startswith("state: float32[2] vs float32[3]")
