"""The online learners' plain ``learn(n)``: its points carry every metric ``moma.train`` logs, it
makes ``moma.train``'s updates, it splits, it takes SB3 callbacks; the labeler seam; the Configs
without SB3."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

import moma
from moma.data import load_demos
from moma.errors import ConfigError

from .test_online import TINY, pendulum_demos  # noqa: F401

GAIL_TINY = dict(steps=256, eval_every=128, eval_episodes=1, n_steps=32, n_envs=2, batch_size=32, n_epochs=1,
                 hidden=(16, 16), f_hidden=(16, 16), f_updates_per_round=4)
SAC_TINY = {**TINY, "hidden": (32, 32)}
ADRIL_TINY = {**SAC_TINY, "f_update_every": 100, "restart_every": 100}
CASES = {"sqil": SAC_TINY, "adril": ADRIL_TINY, "gail": GAIL_TINY}


class Recorder(moma.Callback):
    def __init__(self):
        self.rows: list[tuple[int, dict]] = []
        self.steps: list[int] = []

    def on_point(self, learner, step, metrics):
        self.steps.append(int(step))
        if metrics:
            self.rows.append((int(step), dict(metrics)))


def make(name: str, demos_path, **overrides):
    cls = moma.get_learner(name)
    cfg = cls.Config(**{**CASES[name], **overrides})
    return cls("Pendulum-v1", demos=load_demos(demos_path).first(2), config=cfg, seed=0)


def params(learner) -> dict[str, torch.Tensor]:
    out = {f"policy.{k}": v for k, v in learner.model.policy.state_dict().items()}
    if learner.extra is not None:
        out.update({f"disc.{k}": v for k, v in learner.extra.disc.state_dict().items()})
    return out


def assert_same_params(a, b):
    pa, pb = params(a), params(b)
    assert pa.keys() == pb.keys()
    for key in pa:
        torch.testing.assert_close(pa[key], pb[key], rtol=0, atol=0, msg=f"{key} differs")


def as_logged(step: int, metrics: dict) -> tuple[int, dict]:
    """A point's metrics as the driver writes them: bare keys under train/, no time/, JSON's nulls."""
    row = {(k if "/" in k else f"train/{k}"): (v if math.isfinite(v) else None) for k, v in metrics.items()}
    return step, {k: v for k, v in row.items() if not k.startswith("time/")}


@pytest.mark.parametrize("name", sorted(CASES))
def test_plain_learn_sees_the_rows_and_makes_the_updates_of_moma_train(name, pendulum_demos, tmp_path):
    torch.set_num_threads(1)
    trained = make(name, pendulum_demos)
    moma.train(trained, run_dir=tmp_path / "run", verbose=False, progress=False)
    logged = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    logged = [(r.pop("step"), {k: v for k, v in r.items() if k != "time" and not k.startswith("time/")})
              for r in logged if not any(k.startswith("eval/") for k in r)]

    plain, recorder = make(name, pendulum_demos), Recorder()
    plain.learn(trained.config.steps, callbacks=[recorder])
    assert [as_logged(s, m) for s, m in recorder.rows] == logged
    assert_same_params(plain, trained)
    keys = set().union(*(m for _, m in logged))
    # SB3's records (dumped at episode ends, which the boundaries every 128 steps and AdRIL's restarts
    # every 100 cut short here)
    expected = {"gail": {"train/learning_rate", "train/disc_loss", "train/clip_fraction"},
                "sqil": {"rollout/ep_rew_mean", "train/learning_rate", "train/reward_expert", "train/actor_loss"},
                "adril": {"train/round", "train/q_expert", "train/reward_learner_min"}}[name]
    assert expected <= keys
    if name == "sqil":  # the buffer's statistics: at the boundaries (0, and 200 at the rollout start 208), at the end
        assert [s for s, m in recorder.rows if "round" in m] == [0, 208, 400]


def test_learn_in_pieces_makes_the_updates_of_one_learn(pendulum_demos):
    """AdRIL restarting every 100 steps, boundaries every 200, rollouts of 16: learn(208) crosses
    the restart at 200 in its last rollout; learn(192) starts with the boundary reset."""
    torch.set_num_threads(1)
    whole = make("adril", pendulum_demos).learn(400)
    parts = make("adril", pendulum_demos).learn(208).learn(192)
    assert whole.step == parts.step == 400
    assert_same_params(whole, parts)
    np.testing.assert_array_equal(whole.model.replay_buffer.rewards[:400], parts.model.replay_buffer.rewards[:400])
    assert parts.model._n_updates == whole.model._n_updates and parts._boundaries == whole._boundaries == 2


def test_gail_in_pieces_makes_the_updates_of_one_learn(pendulum_demos):
    torch.set_num_threads(1)
    whole = make("gail", pendulum_demos).learn(256)
    parts = make("gail", pendulum_demos).learn(128).learn(64).learn(64)
    assert_same_params(whole, parts)


def test_linear_rate_runs_over_the_configs_steps_however_learn_is_split(pendulum_demos):
    """steps=512, restart_every=None: after 256 steps the rate is half the initial one,
    in a learn(256) as in the first half of a learn(512), and the second learn(256) goes on from there."""
    torch.set_num_threads(1)
    whole = make("sqil", pendulum_demos, steps=512).learn(512)
    parts = make("sqil", pendulum_demos, steps=512).learn(256)
    lr, optimizer = parts.config.lr, parts.model.actor.optimizer
    assert optimizer.param_groups[0]["lr"] == pytest.approx(lr * 0.5)  # SB3's own progress: 0 here
    parts.learn(256)
    assert optimizer.param_groups[0]["lr"] == 0.0
    assert_same_params(whole, parts)


class CountSteps:
    """Made lazily: an SB3 BaseCallback counting its _on_step calls."""

    @staticmethod
    def make():
        from stable_baselines3.common.callbacks import BaseCallback

        class Count(BaseCallback):
            calls = 0

            def _on_step(self) -> bool:
                Count.calls += 1
                self.logger.record("custom/calls", Count.calls)
                return True

        return Count()


def test_sb3_callbacks_run_beside_moma_callbacks_on_sac_adril(pendulum_demos):
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    torch.set_num_threads(1)
    # Pendulum's episodes are 200 steps (no restart nor boundary cuts them short): SB3's callback
    # stops SB3 at the end of the second
    learner = make("adril", pendulum_demos, restart_every=None, eval_every=5_000, steps=10_000)
    recorder, count = Recorder(), CountSteps.make()
    learner.learn(10_000, callbacks=[count, StopTrainingOnMaxEpisodes(max_episodes=2), recorder])
    assert learner.step == 400 and type(count).calls == 400
    assert recorder.steps[0] == 0 and recorder.steps[-1] == 400
    # what an SB3 callback records reaches the points, with SB3's dump at the first episode's end
    # (a prefix other than train/, rollout/ and time/ becomes a bare a_b)
    assert any("custom_calls" in m for _, m in recorder.rows)
    single = make("adril", pendulum_demos)
    single.learn(32, callbacks=CountSteps.make())  # one SB3 callback alone
    assert single.step == 32
    with pytest.raises(ConfigError, match="Callback"):
        make("adril", pendulum_demos).learn(16, callbacks=[object()])


def test_checkpoints_off_the_boundaries_still_resume_exactly(pendulum_demos, tmp_path):
    """checkpoint_every=96 (boundaries every 200): such a checkpoint resets the envs itself."""
    torch.set_num_threads(1)

    class Killed(Exception):
        pass

    class Kill(moma.Callback):
        def on_point(self, learner, step, metrics):
            if step >= 224:  # after the checkpoint at 192
                raise Killed

    whole = make("sqil", pendulum_demos)
    moma.train(whole, run_dir=tmp_path / "whole", checkpoint_every=96, verbose=False, progress=False)
    with pytest.raises(Killed):
        moma.train(make("sqil", pendulum_demos), run_dir=tmp_path / "parts", checkpoint_every=96, verbose=False,
                   progress=False, callbacks=[Kill()])
    resumed = make("sqil", pendulum_demos)
    moma.train(resumed, run_dir=tmp_path / "parts", checkpoint_every=96, verbose=False, progress=False)
    assert_same_params(whole, resumed)
    assert whole._boundaries == resumed._boundaries == 2 + 4  # 0 and 200 (at 208); 96, 192, 288 and 384 off them


def test_learner_states_from_before_boundaries_in_learn_load(pendulum_demos):
    """Their checkpoints fell on the config's boundaries only: the next is boundaries x eval_every."""
    learner = make("sqil", pendulum_demos).learn(224)  # boundaries at 0 and 200 (the rollout start 208)
    state = learner.state_dict()
    assert (state["boundaries"], state["next_boundary"]) == (2, 400)
    del state["next_boundary"]
    fresh = make("sqil", pendulum_demos)
    fresh.load_state_dict(state)
    assert (fresh._boundaries, fresh._next_boundary) == (2, 400)


def test_sac_diagnostics_and_buffer_stats_draw_no_random_number(pendulum_demos):
    from moma.algorithms.sb3_glue import rng_state, sac_diagnostics

    learner = make("adril", pendulum_demos).learn(64)
    buffer = learner.model.replay_buffer
    before = (rng_state(learner.model), buffer.rng.bit_generator.state)
    assert sac_diagnostics(learner.model, buffer) and buffer.stats()
    after = (rng_state(learner.model), buffer.rng.bit_generator.state)
    assert torch.equal(before[0]["torch"], after[0]["torch"]) and before[1] == after[1]
    np.testing.assert_array_equal(before[0]["numpy"][1], after[0]["numpy"][1])


# -- the labeler seam ------------------------------------------------------------------------------


class HalfLabels:
    """A new reward is a labeler: expert rows 0.5, the learner's -0.25, set up before the first relabel."""

    def setup(self, buffer):
        self.n = len(buffer.expert)

    def relabel(self, buffer):
        return np.full(self.n, 0.5, np.float32), np.full((buffer.size(), buffer.n_envs), -0.25, np.float32)

    def label(self, buffer, obs, action):
        return np.full(buffer.n_envs, -0.25, np.float32)

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


def test_a_new_reward_is_a_labeler_and_nothing_else(pendulum_demos):
    from moma.algorithms.sqil import SQIL

    class HalfSQIL(SQIL):
        def labeler(self):
            return HalfLabels()

    learner = HalfSQIL("Pendulum-v1", demos=load_demos(pendulum_demos).first(2), config=SQIL.Config(**SAC_TINY), seed=0)
    learner.learn(64)
    buffer = learner.model.replay_buffer
    assert (buffer.expert_rewards == 0.5).all() and (buffer.rewards[:64] == -0.25).all()
    assert buffer.stats()["reward_expert"] == 0.5


def test_a_buffer_subclass_sets_itself_up_before_its_first_relabel(pendulum_demos):
    from moma.algorithms.replay import ImitationReplayBuffer, expert_rows
    from moma.algorithms.sb3_glue import make_offpolicy_learner
    from moma.algorithms.sqil import SQILLabels

    class Bonus(ImitationReplayBuffer):
        def __init__(self, *args, bonus: float, **kwargs):
            super().__init__(*args, **kwargs)
            self.bonus = bonus  # set after the base's __init__, used by relabel

        def relabel(self):
            super().relabel()
            self.expert_rewards += self.bonus

    cfg = moma.SQIL.Config(**SAC_TINY)
    demos = load_demos(pendulum_demos).first(2)
    import gymnasium as gym

    rows = expert_rows(demos, gym.spaces.Box(-2.0, 2.0, (1,), np.float32))
    model = make_offpolicy_learner("Pendulum-v1", cfg, 0, rows, SQILLabels(), buffer_class=Bonus, bonus=2.0)
    assert isinstance(model.replay_buffer, Bonus) and model.replay_buffer.stats()["reward_expert"] == 3.0
    with pytest.raises(ConfigError, match="buffer_class"):
        make_offpolicy_learner("Pendulum-v1", cfg, 0, rows, SQILLabels(), buffer_class=dict)


def test_an_offpolicy_learner_takes_its_buffer_class(pendulum_demos):
    """A learner names its buffer (a subclass set up in its own __init__, before the first
    relabel), and it trains, checkpoints and loads as the stock one does."""
    from moma.algorithms.replay import ImitationReplayBuffer
    from moma.algorithms.sqil import SQIL

    class Bonus(ImitationReplayBuffer):
        def __init__(self, *args, bonus: float, **kwargs):
            super().__init__(*args, **kwargs)
            self.bonus = bonus

        def relabel(self):
            super().relabel()
            self.expert_rewards += self.bonus

    class BonusSQIL(SQIL):
        def buffer_class(self):
            return Bonus

        def buffer_kwargs(self):
            return {"bonus": 0.5}

    demos = load_demos(pendulum_demos).first(2)
    learner = BonusSQIL("Pendulum-v1", demos=demos, config=SQIL.Config(**SAC_TINY), seed=0).learn(64)
    buffer = learner.model.replay_buffer
    assert type(buffer) is Bonus and (buffer.expert_rewards == 1.5).all() and buffer.stats()["reward_expert"] == 1.5
    stock = SQIL("Pendulum-v1", demos=demos, config=SQIL.Config(**SAC_TINY), seed=0)
    assert type(stock.model.replay_buffer) is ImitationReplayBuffer
    again = BonusSQIL("Pendulum-v1", demos=demos, config=SQIL.Config(**SAC_TINY), seed=0)
    again.load_state_dict(learner.state_dict())
    assert (again.model.replay_buffer.expert_rewards == 1.5).all()


def test_old_buffer_checkpoints_load(pendulum_demos):
    """A buffer state from before labelers (no "labeler" nor "labelled"; the Gaussian kernel's
    centres among the buffer's keys) loads and continues exactly."""
    from .test_online import add_learner_steps, box_buffer

    kw = dict(labels="adril", round_length=2, kernel="gaussian", n_centres=4, sampling="standard", seed=5)
    a = box_buffer(**kw)
    add_learner_steps(a, 5)
    state = a.state_dict()
    old = {k: v for k, v in state.items() if k not in ("labeler", "labelled")}
    old["centres"] = state["labeler"]["centres"]
    b = box_buffer(**kw)
    b.load_state_dict(old)
    add_learner_steps(a, 3, start=5)
    add_learner_steps(b, 3, start=5)
    np.testing.assert_array_equal(a.rewards[:8], b.rewards[:8])
    for x, y in zip(a.sample(16)[:5], b.sample(16)[:5]):
        torch.testing.assert_close(x, y)


def test_a_buffer_saved_before_its_first_use_is_labelled_after_loading_as_before():
    from .test_online import add_learner_steps, box_buffer

    kw = dict(labels="adril", round_length=2, kernel="gaussian", n_centres=4, sampling="standard", seed=5)
    a, b = box_buffer(**kw), box_buffer(**kw)
    b.load_state_dict(a.state_dict())  # neither has drawn its first centres yet
    assert not b.labelled
    add_learner_steps(a, 4)
    add_learner_steps(b, 4)
    np.testing.assert_array_equal(a.rewards[:4], b.rewards[:4])


# -- the Configs import without SB3 -----------------------------------------------------------------


def test_online_configs_import_without_stable_baselines3():
    code = ("import sys\n"
            "from moma.algorithms.sqil import Config as S\nfrom moma.algorithms.adril import Config as A\n"
            "from moma.algorithms.gail import Config as G\nS(); A(); G()\n"
            "assert 'stable_baselines3' not in sys.modules, sorted(m for m in sys.modules if 'stable' in m)\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_reading_the_policy_or_saving_between_two_learns_changes_no_update(tmp_path):
    """learn, save (which builds .policy), learn gives the weights of learn, learn."""
    import moma

    demos = moma.collect_demos(lambda o: (o[:, 2] > 0).astype(np.int64), "CartPole-v1", 2, seed=0)
    cfg = moma.SQIL.config_for("CartPole-v1", buffer_size=2_000)
    plain = moma.SQIL("CartPole-v1", demos=demos, config=cfg, seed=0).learn(64).learn(64)
    saved = moma.SQIL("CartPole-v1", demos=demos, config=cfg, seed=0).learn(64)
    saved.save(tmp_path / "sqil.zip")
    saved.learn(64)
    for p, q in zip(plain.model.policy.parameters(), saved.model.policy.parameters()):
        assert torch.equal(p, q)
