"""DAeQuIL's pure losses against values worked out by hand."""

import math

import pytest
import torch
from torch import nn

from moma.game.bc import cross_entropy, mse_pairwise, squared_error
from moma.game.onq import discriminator_loss, ftrl_policy_loss
from moma.nets import stack_mlps, stacked_mlp


def _linear(weights, bias):
    layer = nn.Linear(len(weights), 1)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([weights], dtype=torch.float32))
        layer.bias.fill_(bias)
    return nn.Sequential(layer)


def test_discriminator_loss_by_hand():
    # f(m) = m1 + 2 m2: learner points give f = 1, 2 (mean 1.5), expert points 0, 1 (mean 0.5):
    # gap = 1. grad f = (1, 2) everywhere, norm sqrt(5): penalty = 5 * (sqrt(5) - 0)^2 = 25.
    f = _linear([1.0, 2.0], 0.0)
    learner = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    expert = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    loss, m = discriminator_loss(f, learner, expert, gp_weight=5.0, gp_target=0.0)
    assert float(m["f_gap"]) == pytest.approx(1.0)
    assert float(m["f_gradient_penalty"]) == pytest.approx(25.0, rel=1e-6)
    assert float(loss.detach()) == pytest.approx(-1.0 + 25.0, rel=1e-6)
    assert float(m["f_grad_norm"]) == pytest.approx(math.sqrt(5.0), rel=1e-6)


def test_discriminator_loss_signs_push_f_up_on_learner_points():
    f = _linear([0.0], 0.0)
    learner, expert = torch.tensor([[1.0]]), torch.tensor([[-1.0]])
    loss, _ = discriminator_loss(f, learner, expert, gp_weight=0.0)
    loss.backward()
    # d(-gap)/dw = -(1 - (-1)) = -2: gradient descent increases w, so f grows where the learner is
    assert f[0].weight.grad.item() == pytest.approx(-2.0)


def test_ftrl_policy_loss_by_hand():
    # Two rounds. f_0(m) = 2m + 1, f_1(m) = -m (hand-made discriminators, evaluated stacked).
    layers = stack_mlps([_linear([2.0], 1.0), _linear([-1.0], 0.0)])
    learner_m = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]], requires_grad=True)  # (rounds, batch, dim)
    expert_m = torch.tensor([[[0.0], [2.0]], [[1.0], [1.0]]])
    f_learner = stacked_mlp(layers, learner_m).squeeze(-1)  # [[3, 7], [-2, -6]]
    f_expert = stacked_mlp(layers, expert_m).squeeze(-1)  # [[1, 5], [-1, -1]]
    assert f_learner.tolist() == [[3.0, 7.0], [-2.0, -6.0]]
    assert f_expert.tolist() == [[1.0, 5.0], [-1.0, -1.0]]
    # gap = (5 - 3) + (-4 - (-1)) = -1; pi_loss = -1 + 0.1 * 0.5 = -0.95
    loss, m = ftrl_policy_loss(f_learner, f_expert, torch.tensor(0.5), bc_weight=0.1)
    assert float(m["pi_gap"]) == pytest.approx(-1.0)
    assert float(m["pi_gap_last_round"]) == pytest.approx(-3.0)
    assert float(loss.detach()) == pytest.approx(-0.95)
    loss.backward()
    # d loss / d m: round 0 slope 2 over a batch of 2 -> 1; round 1 slope -1 -> -0.5
    assert learner_m.grad.squeeze(-1).tolist() == [[1.0, 1.0], [-0.5, -0.5]]


def test_ftrl_policy_loss_with_round_weights_by_hand():
    # The same two rounds: gaps 2 (round 0) and -3 (round 1). Weights 0.5 and 1:
    # gap = 0.5 * 2 + 1 * (-3) = -2; pi_loss = -2 + 0.1 * 0.5 = -1.95.
    layers = stack_mlps([_linear([2.0], 1.0), _linear([-1.0], 0.0)])
    learner_m = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]], requires_grad=True)
    expert_m = torch.tensor([[[0.0], [2.0]], [[1.0], [1.0]]])
    f_learner = stacked_mlp(layers, learner_m).squeeze(-1)
    f_expert = stacked_mlp(layers, expert_m).squeeze(-1)
    loss, m = ftrl_policy_loss(f_learner, f_expert, torch.tensor(0.5), bc_weight=0.1, round_weights=torch.tensor([0.5, 1.0]))
    assert float(m["pi_gap"]) == pytest.approx(-2.0)
    assert float(loss.detach()) == pytest.approx(-1.95)
    loss.backward()
    # round 0: slope 2, batch of 2, weight 0.5 -> 0.5 each; round 1: slope -1, batch 2, weight 1 -> -0.5
    assert learner_m.grad.squeeze(-1).tolist() == [[0.5, 0.5], [-0.5, -0.5]]
    with pytest.raises(ValueError, match="round_weights has shape"):
        ftrl_policy_loss(f_learner, f_expert, torch.tensor(0.5), bc_weight=0.1, round_weights=torch.ones(3))


def test_stacked_mlp_matches_each_network():
    torch.manual_seed(0)
    nets = [nn.Sequential(nn.Linear(3, 5), nn.ReLU(), nn.Linear(5, 4), nn.ReLU(), nn.Linear(4, 1)) for _ in range(3)]
    x = torch.randn(3, 7, 3)
    out = stacked_mlp(stack_mlps(nets), x, "relu")
    expected = torch.stack([net(x[k]) for k, net in enumerate(nets)])
    assert torch.allclose(out, expected, atol=1e-6)


def test_bc_terms_by_hand():
    logits = torch.log(torch.tensor([[0.5, 0.25, 0.25]]))
    assert float(cross_entropy(logits, torch.tensor([1]))) == pytest.approx(math.log(4.0), rel=1e-6)
    assert float(squared_error(torch.tensor([[0.5, 0.0], [1.0, 1.0]]), torch.tensor([[0.0, 0.0], [0.0, 1.0]]))) == pytest.approx((0.25 + 1.0) / 2)


def test_pairwise_bc_by_hand():
    # predictions 1 and 3, labels 0 and 4: pairs (1-0)^2, (1-4)^2, (3-0)^2, (3-4)^2 = 1, 9, 9, 1 -> 5.
    pred = torch.tensor([[1.0], [3.0]], requires_grad=True)
    labels = torch.tensor([0.0, 4.0])  # (batch,), as the authors' code passes them
    loss = mse_pairwise(pred, labels)
    assert float(loss) == pytest.approx(5.0)
    # = mean_i (p_i - 2)^2 + var(labels) = 1 + 4; per sample it would be (1 + 1) / 2 = 1.
    assert float(squared_error(pred, labels)) == pytest.approx(1.0)
    loss.backward()
    assert pred.grad.reshape(-1).tolist() == pytest.approx([-1.0, 1.0])  # d/dp_i (p_i - 2)^2 / 2: to the mean label
    # the authors' broadcast, (32, 1) minus (32,), is the same number
    p, t = torch.randn(32, 1), torch.randn(32)
    assert float(mse_pairwise(p, t)) == pytest.approx(float(((p - t) ** 2).mean()), rel=1e-6)
