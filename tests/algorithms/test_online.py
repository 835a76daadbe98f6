"""Shared online pieces: the imitation replay buffer, checkpoints and exact resume, the policy."""

from __future__ import annotations

from tests.algorithms.rounds import build
import logging

import gymnasium as gym
import numpy as np
import pytest
import torch

from moma.algorithms.adril import GaussianKernelLabels, IndicatorLabels
from moma.algorithms.replay import ExpertRows, ImitationReplayBuffer
from moma.algorithms.sb3_glue import to_moma_policy
from moma.algorithms.sqil import SQILLabels
from moma.game.online import EXPERT_ROUND

BOX_OBS = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
BOX_ACT = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


def make_expert(n: int, act_dim: int = 1, discrete: bool = False) -> ExpertRows:
    # expert observations are >= 100 so that a sampled row says where it came from
    obs = 100.0 + np.arange(2 * n, dtype=np.float32).reshape(n, 2)
    acts = np.zeros((n, 1), np.int64) if discrete else np.full((n, act_dim), 0.5, np.float32)
    return ExpertRows(obs=obs, acts=acts, next_obs=obs + 1, dones=np.zeros(n, np.float32))


def add_learner_steps(buf: ImitationReplayBuffer, n: int, start: int = 0, timeout_at: int | None = None) -> None:
    for t in range(start, start + n):
        obs = np.array([[float(t), 0.0]], np.float32)
        done = np.array([t == timeout_at])
        infos = [{"TimeLimit.truncated": True}] if t == timeout_at else [{}]
        buf.add(obs, obs + 1, np.array([[0.1]], np.float32), np.array([123.0]), done, infos)


def labeler(labels: str = "sqil", weighting: str = "count", reward_scale=None, kernel: str = "indicator", bandwidth: float = 1.0,
            n_centres: int = 1024):
    """SQIL's or AdRIL's labeler, as the learners build them."""
    if labels == "sqil":
        return SQILLabels()
    if kernel == "gaussian":
        return GaussianKernelLabels(bandwidth, n_centres)
    return IndicatorLabels(weighting, reward_scale)


def box_buffer(**kw) -> ImitationReplayBuffer:
    kw.setdefault("expert", make_expert(3))
    names = ("labels", "weighting", "reward_scale", "kernel", "bandwidth", "n_centres")
    labels = labeler(**{k: kw.pop(k) for k in names if k in kw})
    return ImitationReplayBuffer(kw.pop("buffer_size", 100), BOX_OBS, BOX_ACT, device="cpu", labeler=labels, **kw)


def test_round_field_and_adril_labels_by_hand():
    buf = box_buffer(labels="adril", round_length=2, sampling="standard")
    add_learner_steps(buf, 5)
    # rounds are a field of their own: steps 0-1 round 0, 2-3 round 1, step 4 round 2 (current)
    np.testing.assert_array_equal(buf.rounds[:5, 0], [0, 0, 1, 1, 2])
    assert buf.current_round == 2
    # |D_E| = 3 (scale 3: expert rows 1), |D̄_2| = 4 rows of rounds 0 and 1: -3/4; current: 0.
    np.testing.assert_allclose(buf.expert_rewards, [1, 1, 1])
    np.testing.assert_allclose(buf.rewards[:5, 0], [-0.75, -0.75, -0.75, -0.75, 0.0])
    # the env's reward (123) never reaches the buffer
    assert not np.any(buf.rewards == 123.0)


def test_adril_relabels_every_round():
    buf = box_buffer(labels="adril", round_length=2, sampling="standard", reward_scale=1.0)
    add_learner_steps(buf, 2)
    np.testing.assert_allclose(buf.rewards[:2, 0], [-0.5, -0.5])  # round 0 is now past: -1/2
    add_learner_steps(buf, 2, start=2)
    np.testing.assert_allclose(buf.rewards[:4, 0], [-0.25] * 4)  # |D̄_2| = 4
    np.testing.assert_allclose(buf.expert_rewards, [1 / 3] * 3)  # scale 1: +1/|D_E|


def test_sqil_labels_in_buffer():
    buf = box_buffer(labels="sqil")
    add_learner_steps(buf, 4)
    np.testing.assert_allclose(buf.expert_rewards, 1.0)
    np.testing.assert_allclose(buf.rewards[:4, 0], 0.0)


def test_samples_carry_their_labels_and_standard_proportions():
    buf = box_buffer(labels="adril", round_length=2, sampling="standard", seed=1)
    add_learner_steps(buf, 5)  # 3 expert rows, 5 learner rows
    s = buf.sample(8000)
    is_expert = (s.observations[:, 0] >= 100).numpy()
    # standard sampling: uniform over the 8 rows -> 3/8 expert (4 standard errors)
    assert abs(is_expert.mean() - 3 / 8) < 4 * np.sqrt(3 / 8 * 5 / 8 / 8000)
    rewards = s.rewards.numpy().reshape(-1)
    np.testing.assert_allclose(rewards[is_expert], 1.0)
    learner_t = s.observations[~is_expert, 0].numpy().astype(int)
    np.testing.assert_allclose(rewards[~is_expert], np.where(learner_t < 4, -0.75, 0.0))
    assert s.rewards.shape == (8000, 1) and s.dones.shape == (8000, 1)


@pytest.mark.parametrize("fraction", [0.5, 0.25])
def test_balanced_sampling_takes_the_expert_fraction(fraction):
    buf = box_buffer(labels="sqil", sampling="balanced", expert_fraction=fraction)
    add_learner_steps(buf, 50)
    for _ in range(3):
        s = buf.sample(256)
        is_expert = (s.observations[:, 0] >= 100).numpy()
        assert is_expert.sum() == round(fraction * 256)
        np.testing.assert_array_equal(s.rewards.numpy().reshape(-1), is_expert.astype(np.float32))


def test_expert_rows_survive_wraparound_and_rounds_follow():
    buf = box_buffer(labels="adril", round_length=3, buffer_size=4, sampling="standard")
    add_learner_steps(buf, 6)
    assert buf.full and buf.n_learner == 4
    # rows hold steps 4, 5, 2, 3 (circular): rounds 1, 1, 0, 1; current round 2
    np.testing.assert_array_equal(buf.observations[:4, 0, 0], [4, 5, 2, 3])
    np.testing.assert_array_equal(buf.rounds[:4, 0], [1, 1, 0, 1])
    assert buf.current_round == 2
    np.testing.assert_allclose(buf.rewards[:4, 0], [-0.75] * 4)  # 4 past rows stored, scale 3
    assert (buf.expert.obs >= 100).all() and len(buf.expert) == 3


def test_timeouts_are_not_terminal():
    buf = box_buffer(labels="sqil", sampling="standard")
    add_learner_steps(buf, 4, timeout_at=2)
    s = buf._gather(np.array([], int), np.arange(4))
    np.testing.assert_array_equal(s.dones.numpy().reshape(-1), [0, 0, 0, 0])


def test_authors_weighting_in_the_buffer_counts_trajectories_and_completed_episodes():
    rows = make_expert(3)
    buf = box_buffer(labels="adril", round_length=4, sampling="standard", weighting="authors",
                     expert=ExpertRows(rows.obs, rows.acts, rows.next_obs, rows.dones, n_trajectories=2))
    # round 0: steps 0-3 (an episode ends at step 2); round 1: steps 4-7 (one ends at 6); round 2: 8-9
    for t in range(10):
        obs = np.array([[float(t), 0.0]], np.float32)
        ends = t in (2, 6)
        buf.add(obs, obs + 1, np.array([[0.1]], np.float32), np.array([0.0]), np.array([ends]),
                [{"TimeLimit.truncated": True}] if ends else [{}])
    assert buf.current_round == 2
    # the authors' numbers (scale 1): expert rows 1/2 trajectories; at round 2 round 0 is penalised
    # by 1 over the 2 episodes completed in rounds 0-1, round 1 (just finished) and 2 get 0
    np.testing.assert_allclose(buf.expert_rewards, [0.5, 0.5, 0.5])
    np.testing.assert_allclose(buf.rewards[:10, 0], [-0.5] * 4 + [0.0] * 6)
    with pytest.raises(Exception, match="trajectories"):
        box_buffer(labels="adril", weighting="authors").relabel()  # ExpertRows without n_trajectories


def test_discrete_buffer():
    buf = ImitationReplayBuffer(10, BOX_OBS, gym.spaces.Discrete(3), device="cpu", expert=make_expert(2, discrete=True), labeler=SQILLabels())
    buf.add(np.zeros((1, 2), np.float32), np.zeros((1, 2), np.float32), np.array([[2]]), np.array([0.0]), np.array([False]), [{}])
    s = buf.sample(4)
    assert s.actions.shape == (4, 1)
    assert set(s.actions.numpy().reshape(-1).tolist()) <= {0, 2}


def test_gaussian_kernel_buffer():
    buf = box_buffer(labels="adril", round_length=2, kernel="gaussian", bandwidth=1.0, n_centres=16, sampling="standard")
    add_learner_steps(buf, 5)
    # expert rows sit near the expert centres, far from the learner's: positive; learner rows of
    # earlier rounds sit on learner centres, far from the expert's: negative
    assert (buf.expert_rewards > 0).all()
    assert (buf.rewards[:4, 0] < 0).all()


def test_buffer_state_round_trip():
    a = box_buffer(labels="adril", round_length=2, seed=3, sampling="standard")
    add_learner_steps(a, 5)
    a.sample(7)
    b = box_buffer(labels="adril", round_length=2, seed=99, sampling="standard")
    b.load_state_dict(a.state_dict())
    sa, sb = a.sample(32), b.sample(32)
    for x, y in zip(sa[:5], sb[:5]):
        torch.testing.assert_close(x, y)
    assert b.current_round == a.current_round and b.pos == a.pos


def test_invalid_options_are_named():
    from moma.errors import ConfigError

    with pytest.raises(ConfigError, match="sampling"):
        box_buffer(sampling="uniform")
    with pytest.raises(ConfigError, match="labeler must have setup"):
        ImitationReplayBuffer(10, BOX_OBS, BOX_ACT, device="cpu", expert=make_expert(3), labeler="sqil")
    with pytest.raises(ConfigError, match="weighting"):
        IndicatorLabels("authorz")


# -- end to end: a tiny learner through the trainer contract ----------------------------------------


@pytest.fixture(scope="module")
def pendulum_demos(tmp_path_factory):
    """Two short Pendulum "demonstrations" (random actions: only the plumbing is under test)."""
    from moma.data import Dataset, Trajectory, save_demos
    from moma.envs import make_env

    env = make_env("Pendulum-v1")
    rng = np.random.default_rng(12345)  # not the learner's seed: its first random actions differ
    trajs = []
    for k in range(2):
        obs, _ = env.reset(seed=k)
        all_obs, acts = [obs], []
        for _ in range(50):
            a = rng.uniform(-2, 2, size=(1,)).astype(np.float32)
            obs, _, term, trunc, _ = env.step(a)
            all_obs.append(obs)
            acts.append(a)
        trajs.append(Trajectory(obs=np.array(all_obs), acts=np.array(acts), truncated=True))
    path = tmp_path_factory.mktemp("demos") / "pendulum.npz"
    save_demos(Dataset(trajs, env_id="Pendulum-v1"), path)
    return path


TINY = dict(steps=400, eval_every=200, eval_episodes=1, learning_starts=50, train_freq=16, gradient_steps=2,
            batch_size=32, hidden=[32, 32], buffer_size=10_000)


class Interrupt(Exception):
    pass


def make_ctx(spec, run_dir, stop_after: int | None = None):
    """A RunContext as the runner builds it (resuming from the run's checkpoint when present);
    ``stop_after``: raise after that many checkpoints, as a kill would."""
    from moma.experiments.context import RunContext, load_checkpoint_file
    from moma.logging import MetricsLogger

    checkpoint = load_checkpoint_file(run_dir / "checkpoint.pt")
    logger = MetricsLogger(run_dir, resume=checkpoint["logger"], tensorboard=False) if checkpoint else MetricsLogger(run_dir, fresh=True, tensorboard=False)

    class Ctx(RunContext):
        saves = 0

        def save_checkpoint(self, state):
            super().save_checkpoint(state)
            Ctx.saves += 1
            if stop_after is not None and Ctx.saves >= stop_after:
                raise Interrupt

    if checkpoint:
        from moma.logging import truncate_lines

        truncate_lines(run_dir / "evals.jsonl", int(checkpoint["evals"]))
    return Ctx(spec, run_dir, logger, logging.getLogger("test"), checkpoint)


def final_params(run_dir):
    return torch.load(run_dir / "policy.pt", weights_only=False)["state_dict"]


def run_algorithm(module, spec, run_dir, stop_after=None):
    ctx = make_ctx(spec, run_dir, stop_after)
    try:
        from moma.experiments import trainers
        return trainers.train_run(spec, ctx)
    finally:
        ctx.logger.close()


def check_resume_is_exact(module, spec, tmp_path):
    from moma.logging import read_jsonl

    torch.set_num_threads(1)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_algorithm(module, spec, whole)
    with pytest.raises(Interrupt):
        run_algorithm(module, spec, parts, stop_after=2)  # killed after the checkpoint at 200 steps
    assert (parts / "checkpoint.pt").exists() and not (parts / "policy.pt").exists()
    run_algorithm(module, spec, parts)  # resumed from the checkpoint
    a, b = final_params(whole), final_params(parts)
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=f"{key} differs after resume")
    ea, eb = read_jsonl(whole / "evals.jsonl"), read_jsonl(parts / "evals.jsonl")
    assert [e["step"] for e in ea] == [e["step"] for e in eb] == [0, 200, 400]
    assert [e["returns"] for e in ea] == [e["returns"] for e in eb]


def test_policy_conversion_matches_sb3_predictions(pendulum_demos):
    from moma.algorithms import adril
    from moma.experiments import RunSpec

    spec = RunSpec("adril", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides=TINY)
    model = build(adril, spec, adril.Config(**{**TINY, "hidden": (32, 32)}))
    pol = to_moma_policy(model)
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    np.testing.assert_allclose(pol.act(obs), model.predict(obs, deterministic=True)[0], rtol=1e-5, atol=1e-6)
    assert model.replay_buffer.rounds.dtype == np.int32 and len(model.replay_buffer.expert) == 100
    assert (model.replay_buffer.rounds == EXPERT_ROUND - 1).all()  # no learner row yet


def test_authors_weighting_refuses_rounds_with_no_completed_episode():
    # their code divides by the learner's completed episodes: rounds shorter than an episode
    rows = make_expert(3)
    buf = box_buffer(labels="adril", round_length=4, sampling="standard", weighting="authors",
                     expert=ExpertRows(rows.obs, rows.acts, rows.next_obs, rows.dones, n_trajectories=2))
    with pytest.raises(Exception, match="completed episodes"):
        add_learner_steps(buf, 4)  # round 0 ends without an episode end
