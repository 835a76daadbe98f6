"""SQIL: Table 9's defaults, labels and balanced batches inside SB3's SAC, soft Q-learning for
discrete actions (Boltzmann policy), exact resume with DQN's counters."""

from __future__ import annotations

from tests.algorithms.rounds import build
import numpy as np
import pytest
import torch

from moma.algorithms import sqil
from moma.experiments import RunSpec

from .test_online import TINY, check_resume_is_exact, pendulum_demos, run_algorithm  # noqa: F401

DQN_TINY = dict(steps=400, eval_every=200, eval_episodes=1, hidden_discrete=[16, 16], dqn_batch_size=16,
                dqn_target_update_interval=50, buffer_size=5_000)


@pytest.fixture(scope="module")
def cartpole_demos(tmp_path_factory):
    from moma.data import Dataset, Trajectory, save_demos
    from moma.envs import make_env

    env = make_env("CartPole-v1")
    trajs = []
    for k in range(3):
        obs, _ = env.reset(seed=k)
        all_obs, acts, term, trunc = [obs], [], False, False
        while not (term or trunc):
            a = int(obs[2] + 0.5 * obs[3] > 0)  # a simple balancing rule as the "expert"
            obs, _, term, trunc, _ = env.step(a)
            all_obs.append(obs)
            acts.append(a)
        trajs.append(Trajectory(obs=np.array(all_obs), acts=np.array(acts), terminated=term, truncated=trunc))
    path = tmp_path_factory.mktemp("demos") / "cartpole.npz"
    save_demos(Dataset(trajs, env_id="CartPole-v1"), path)
    return path


def test_defaults_are_table_9():
    cfg = sqil.Config()
    assert (cfg.gamma, cfg.tau, cfg.train_freq, cfg.gradient_steps, cfg.lr) == (0.98, 0.02, 64, 64, 7.3e-4)
    assert cfg.sampling == "balanced" and cfg.expert_fraction == 0.5 and cfg.hidden == (256, 256)


def test_sac_batches_are_half_expert_with_labels(pendulum_demos):
    spec = RunSpec("sqil", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides=TINY)
    model = build(sqil, spec, sqil.Config(**{**TINY, "hidden": (32, 32)}))
    model.learn(128)  # SB3 fills the buffer through our add() (train_freq 16: 8 rollouts)
    buf = model.replay_buffer
    assert buf.n_learner == 128 and (buf.rounds[:128] == 0).all()
    # a row is the expert's when its (s, a) is (the learner may start from the same s_0)
    key = lambda o, a: tuple(np.round(np.concatenate([o, a]), 5))  # noqa: E731
    expert_rows = {key(o, a) for o, a in zip(buf.expert.obs, buf.expert.acts)}
    s = buf.sample(256)
    from_expert = np.array([key(o, a) in expert_rows for o, a in zip(s.observations.numpy(), s.actions.numpy())])
    assert from_expert.sum() == 128
    np.testing.assert_array_equal(s.rewards.numpy().reshape(-1), from_expert.astype(np.float32))
    # SAC's buffer actions are in [-1, 1]; the expert's were rescaled from Pendulum's [-2, 2]
    assert s.actions.abs().max() <= 1.0


def test_boltzmann_policy_samples_softmax_of_q(cartpole_demos):
    spec = RunSpec("sqil", "CartPole-v1", data=str(cartpole_demos), n_trajectories=3, overrides=DQN_TINY)
    model = build(sqil, spec, sqil.Config(**{**DQN_TINY, "hidden_discrete": (16, 16)}))
    assert model.exploration_rate == 0.0  # all exploration is the Boltzmann policy's
    obs = np.zeros((1, 4), np.float32)
    with torch.no_grad():
        q = model.q_net(torch.as_tensor(obs))
    p = torch.softmax(q, -1).numpy()[0]
    torch.manual_seed(0)
    draws = np.array([model.predict(obs, deterministic=False)[0][0] for _ in range(2000)])
    assert abs((draws == 1).mean() - p[1]) < 4 * np.sqrt(p[1] * p[0] / 2000) + 1e-3
    assert model.predict(obs, deterministic=True)[0][0] == int(q.argmax())


def test_discrete_resume_is_exact(cartpole_demos, tmp_path):
    spec = RunSpec("sqil", "CartPole-v1", data=str(cartpole_demos), n_trajectories=3, overrides=DQN_TINY)
    check_resume_is_exact(sqil, spec, tmp_path)


def test_sac_train_run(pendulum_demos, tmp_path):
    spec = RunSpec("sqil", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides=TINY)
    out = run_algorithm(sqil, spec, tmp_path)
    assert out["env_steps"] >= 400 and (tmp_path / "policy.zip").exists()
