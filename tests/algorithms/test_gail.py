"""GAIL: the reward wrapper's sign, the discriminator learning, exact resume, early termination."""

from __future__ import annotations

from tests.algorithms.rounds import build
import numpy as np
import pytest
import torch

from moma.algorithms import gail
from moma.experiments import RunSpec

from .test_online import check_resume_is_exact, pendulum_demos, run_algorithm  # noqa: F401

TINY = dict(steps=256, eval_every=128, eval_episodes=1, n_steps=32, n_envs=2, batch_size=32, n_epochs=1,
            hidden=[16, 16], f_hidden=[16, 16], f_updates_per_round=4)


def test_defaults_are_table_8():
    cfg = gail.Config()
    assert cfg.n_steps == 1024 and cfg.expert_batch_size == 32 and cfg.f_hidden == (256, 256)


def test_wrapper_rewards_are_minus_log_one_minus_d(pendulum_demos):
    spec = RunSpec("gail", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides=TINY)
    model, state = build(gail, spec, gail.Config(**{**TINY, "hidden": (16, 16), "f_hidden": (16, 16)}))
    venv = state.wrapper
    obs = venv.reset()
    acts = np.zeros((2, 1), np.float32)
    _, rewards, _, infos = venv.step(acts)
    with torch.no_grad():
        d = torch.sigmoid(state.disc(torch.as_tensor(obs), torch.as_tensor(acts))).numpy()
    np.testing.assert_allclose(rewards, -np.log(1 - d), rtol=1e-5)
    assert "env_reward" in infos[0] and len(venv.pairs) == 1


def test_discriminator_learns_to_tell_expert_from_generator(pendulum_demos):
    spec = RunSpec("gail", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides=TINY)
    cfg = gail.Config(**{**TINY, "hidden": (16, 16), "f_hidden": (32, 32), "f_updates_per_round": 100})
    model, state = build(gail, spec, cfg)
    venv = state.wrapper
    venv.reset()
    for _ in range(50):  # the generator acts +2 everywhere; the "expert" acted uniformly
        venv.step(np.full((2, 1), 2.0, np.float32))
    metrics = state.train_discriminator()
    assert metrics["disc_learner_acc"] > 0.8 and metrics["disc_expert_acc"] > 0.6
    # and the generator's reward follows: lower for its own actions than for the expert's
    e_obs, e_acts = state.expert_obs[:64], state.expert_acts[:64]
    with torch.no_grad():
        r_expert = gail.gail_reward(state.disc(e_obs, e_acts)).mean()
        r_gen = gail.gail_reward(state.disc(e_obs, torch.full_like(e_acts, 2.0))).mean()
    assert r_expert > r_gen


def test_train_run_and_resume(pendulum_demos, tmp_path):
    spec = RunSpec("gail", "Pendulum-v1", data=str(pendulum_demos), n_trajectories=2, overrides={**TINY, "steps": 400, "eval_every": 200})
    check_resume_is_exact(gail, spec, tmp_path)


def test_early_termination_is_fine(tmp_path):
    # CartPole ends episodes early at different lengths: no variable-horizon error.
    from moma.data import Dataset, Trajectory, save_demos
    from moma.envs import make_env

    env = make_env("CartPole-v1")
    trajs = []
    for k in range(2):
        obs, _ = env.reset(seed=k)
        all_obs, acts, term = [obs], [], False
        while not term:
            a = k % 2
            obs, _, term, trunc, _ = env.step(a)
            all_obs.append(obs)
            acts.append(a)
        trajs.append(Trajectory(obs=np.array(all_obs), acts=np.array(acts), terminated=True))
    path = tmp_path / "cartpole.npz"
    save_demos(Dataset(trajs, env_id="CartPole-v1"), path)
    spec = RunSpec("gail", "CartPole-v1", data=str(path), n_trajectories=2, overrides=TINY)
    out = run_algorithm(gail, spec, tmp_path / "run")
    assert np.isfinite(out["final_return"]) and out["env_steps"] >= 256
