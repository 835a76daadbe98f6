"""ctx.save_policy writes each kind of policy in the form that loads back with one call."""

import logging

import gymnasium as gym
import numpy as np

from moma.experiments.context import RunContext
from moma.experiments.spec import RunSpec
from moma.logging import MetricsLogger


def _ctx(tmp_path):
    spec = RunSpec("toy", "CartPole-v1", seed=0)
    return RunContext(spec, tmp_path, MetricsLogger(tmp_path), logging.getLogger("t"), None)


def test_moma_policy_saves_as_a_zip_that_load_policy_reads(tmp_path):
    from moma.policies import MomaPolicy, load_policy

    p = MomaPolicy(gym.spaces.Box(-1, 1, (4,)), gym.spaces.Discrete(2), hidden=(8,))
    path = _ctx(tmp_path).save_policy(p)
    assert path.name == "policy.zip"
    obs = np.zeros((3, 4), dtype=np.float32)
    np.testing.assert_array_equal(load_policy(path).act(obs), p.act(obs))


def test_sb3_model_saves_as_its_own_zip(tmp_path):
    from stable_baselines3 import PPO

    from moma.experts import load_expert

    model = PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=64, seed=0, device="cpu")
    path = _ctx(tmp_path).save_policy(model)
    assert path.name == "policy.zip" and not list(tmp_path.glob(".*tmp*"))
    obs = np.zeros((2, 4), dtype=np.float32)
    np.testing.assert_array_equal(load_expert(path).act(obs), model.predict(obs, deterministic=True)[0])


def test_anything_else_uses_torch_save(tmp_path):
    import torch

    path = _ctx(tmp_path).save_policy({"w": torch.ones(2)})
    assert path.name == "policy.pt"
    torch.testing.assert_close(torch.load(path)["w"], torch.ones(2))
