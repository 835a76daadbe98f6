"""Moment maps: the default (s, a) and the forest's crash indicator, state and heading change."""

import math

import numpy as np
import pytest
import torch

from moma.algorithms.moments import ForestMoments, StateActionMoments, default_moments
from moma.envs.forest import Forest
from moma.errors import ConfigError


def test_state_action_moments_concatenate():
    m = StateActionMoments(3, 2)
    out = m(torch.tensor([[1.0, 2.0, 3.0]]), torch.tensor([[0.25, 0.75]]))
    assert m.dim == 5
    assert out.tolist() == [[1.0, 2.0, 3.0, 0.25, 0.75]]


def _random_states(forest, n, seed=0):
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(5, 95, n), rng.uniform(0, 95, n)
    theta, heading = rng.uniform(0, math.pi, n), rng.uniform(0, math.pi, n)
    bit = forest.blocked(x, y, theta)
    return torch.tensor(np.stack([x, y, theta, bit], 1), dtype=torch.float32), torch.tensor(heading[:, None], dtype=torch.float32)


def test_forest_moments_layout_and_heading_change():
    m = ForestMoments(crash="hard")
    obs = torch.tensor([[50.0, 20.0, math.pi / 2, 0.0]])
    out = m(obs, torch.tensor([[math.pi / 4]]))
    assert m.dim == 6 and out.shape == (1, 6)
    assert out[0, 1:5].tolist() == pytest.approx([0.5, 0.2, 0.5, 0.0])
    assert out[0, 5].item() == pytest.approx(math.pi / 4)
    metres = ForestMoments(crash="hard", units="metres")(obs, torch.tensor([[math.pi / 4]]))
    assert metres[0, 1:5].tolist() == pytest.approx([50.0, 20.0, math.pi / 2, 0.0])  # the notebook's units
    assert metres[0, [0, 5]].tolist() == pytest.approx(out[0, [0, 5]].tolist())  # crash and |a - theta| unchanged
    with pytest.raises(ConfigError, match="units must be one of"):
        ForestMoments(units="feet")


def test_soft_crash_agrees_with_forest_blocked_and_has_a_gradient():
    forest = Forest.from_seed(0)
    obs, heading = _random_states(forest, 2000)
    hard = ForestMoments(forest, crash="hard")(obs, heading)[:, 0]
    heading.requires_grad_(True)
    soft = ForestMoments(forest, crash="soft")(obs, heading)[:, 0]
    assert hard.tolist() == forest.blocked(obs[:, 0].numpy(), obs[:, 1].numpy(), heading.detach()[:, 0].numpy()).tolist()
    agreement = ((soft > 0.5).float() == hard).float().mean().item()
    assert agreement > 0.97, agreement
    # the surrogate tells the heading which way is clear: non-zero gradients near trunks
    soft.sum().backward()
    near = (soft.detach() > 0.05) & (soft.detach() < 0.95)
    assert near.sum() > 10 and (heading.grad[near, 0].abs() > 1e-4).float().mean() > 0.9


def test_bit_crash_reads_the_observation_and_is_constant_in_the_heading():
    m = ForestMoments(crash="bit")
    obs = torch.tensor([[50.0, 20.0, 1.0, 1.0], [50.0, 20.0, 1.0, 0.0]])
    a = torch.tensor([[0.3], [2.0]], requires_grad=True)
    out = m(obs, a)
    assert out[:, 0].tolist() == [1.0, 0.0]
    out[:, 0].sum().backward()
    assert a.grad.abs().sum().item() == 0.0


def test_forest_moments_read_the_heading_the_env_flies():
    m = ForestMoments(crash="soft")
    obs = torch.tensor([[50.0, 0.0, math.pi / 2, 1.0], [50.0, 0.0, math.pi / 2, 1.0]])
    proposed = torch.tensor([[4.0], [-1.0]], requires_grad=True)  # the env clips these to pi and 0
    out = m(obs, proposed)
    assert torch.allclose(out, m(obs, torch.tensor([[math.pi], [0.0]])))
    assert out[:, -1].tolist() == pytest.approx([math.pi / 2, math.pi / 2])  # |clipped heading - theta|
    out.sum().backward()
    assert proposed.grad.abs().max().item() == 0.0  # no gradient from past the bounds


def test_forest_moments_reject_unknown_modes():
    with pytest.raises(ConfigError, match="crash must be one of"):
        ForestMoments(crash="maybe")
    assert isinstance(default_moments("moma/Forest-v0", 4, 1), ForestMoments)
    assert isinstance(default_moments("CartPole-v1", 4, 2), StateActionMoments)
