"""The offline losses and penalties against values worked out by hand."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from moma.game.bc import bc_cross_entropy, bc_gaussian_nll, bc_mse_loss
from moma.game.offline import (
    absorbing_transitions,
    advil_f_loss,
    advil_gap,
    advil_pi_loss,
    log_mean_exp,
    valuedice_losses,
    valuedice_objective,
)
from moma.game.penalties import (
    gradient_norm_penalty,
    gradient_penalty,
    orthogonal_penalty,
    orthogonal_regularizer,
    relu_mlp_input_gradient,
)


def test_gradient_norm_penalty_by_hand():
    # norms 5 and ~0: 10 * ((5 - 0.4)^2 + (0 - 0.4)^2) / 2 = 10 * (21.16 + 0.16) / 2 = 106.6
    g = torch.tensor([[3.0, 4.0], [0.0, 0.0]])
    loss, m = gradient_norm_penalty(g, target=0.4, weight=10.0)
    assert loss.item() == pytest.approx(106.6, abs=1e-4)
    assert m["grad_norm"].item() == pytest.approx(2.5, abs=1e-5)


def test_gradient_penalty_of_a_linear_function_by_hand():
    # f(x) = 3 x0 + 4 x1 has gradient norm 5 everywhere: weight * (5 - 1)^2 = 2 * 16 = 32
    f = lambda x: x @ torch.tensor([3.0, 4.0])  # noqa: E731
    loss, _ = gradient_penalty(f, torch.randn(7, 2), target=1.0, weight=2.0)
    assert loss.item() == pytest.approx(32.0, rel=1e-6)


def test_gradient_penalty_reaches_the_parameters():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Linear(8, 1))
    loss, _ = gradient_penalty(lambda x: net(x), torch.randn(16, 3), target=0.4, weight=10.0)
    loss.backward()
    assert net[0].weight.grad is not None and net[0].weight.grad.abs().sum() > 0


def test_orthogonal_penalty_rows_and_columns_by_hand():
    w = torch.tensor([[1.0, 2.0, 0.0], [0.0, 1.0, 1.0]])
    # W W^T = [[5, 2], [2, 2]]: off-diagonal squares 4 + 4 = 8
    rows, _ = orthogonal_penalty([w], weight=0.5, gram="rows")
    assert rows.item() == pytest.approx(4.0)
    # W^T W = [[1, 2, 0], [2, 5, 1], [0, 1, 1]]: off-diagonal squares 4 + 4 + 1 + 1 = 10
    cols, _ = orthogonal_penalty([w], weight=1.0, gram="columns")
    assert cols.item() == pytest.approx(10.0)
    stacked, _ = orthogonal_penalty([torch.stack([w, 2 * w])], weight=1.0, gram="columns")
    assert stacked.tolist() == pytest.approx([10.0, 160.0])  # scaling W by 2 scales W^T W by 4


def test_orthogonal_regularizer_on_modules():
    net = nn.Sequential(nn.Linear(3, 2), nn.ReLU(), nn.Linear(2, 1))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0, 2.0, 0.0], [0.0, 1.0, 1.0]]))
        net[2].weight.copy_(torch.tensor([[1.0, 1.0]]))
    hidden_only, _ = orthogonal_regularizer(net, 1.0)  # the default: hidden layers, W W^T
    assert hidden_only.item() == pytest.approx(8.0)
    # the last layer's W^T W = [[1, 1], [1, 1]] adds 2
    every, _ = orthogonal_regularizer(net, 1.0, gram="columns", include_last=True)
    assert every.item() == pytest.approx(12.0)


@pytest.mark.parametrize("stacked", [False, True])
def test_relu_mlp_input_gradient_equals_autograd(stacked):
    g = torch.Generator().manual_seed(0)
    sizes = [5, 7, 6, 1]
    lead = (3,) if stacked else ()
    ws = [torch.randn(*lead, o, i, generator=g) for i, o in zip(sizes[:-1], sizes[1:])]
    bs = [torch.randn(*lead, o, generator=g) for o in sizes[1:]]
    x = torch.randn(*lead, 11, 5, generator=g, requires_grad=True)

    def f(inp):
        h = inp
        for i, (w, b) in enumerate(zip(ws, bs)):
            h = h @ w.transpose(-1, -2) + b.unsqueeze(-2)
            if i < len(ws) - 1:
                h = torch.relu(h)
        return h

    (expected,) = torch.autograd.grad(f(x).sum(), x)
    got = relu_mlp_input_gradient(ws, bs, x.detach())
    torch.testing.assert_close(got, expected)


def test_bc_losses_by_hand():
    pred = torch.tensor([[0.0, 1.0], [1.0, 1.0]])
    target = torch.tensor([[1.0, 1.0], [1.0, -1.0]])
    loss, _ = bc_mse_loss(pred, target)
    assert loss.item() == pytest.approx((1 + 0 + 0 + 4) / 4)
    # log_std 0: per action 0.5 z^2 + 0.5 log(2 pi); summed over 2 dims, mean over 2 rows
    nll, _ = bc_gaussian_nll(pred, torch.zeros(2), target)
    assert nll.item() == pytest.approx((0.5 * (1 + 0) + 0.5 * (0 + 4)) / 2 + math.log(2 * math.pi))
    logits = torch.tensor([[0.0, math.log(3.0)], [0.0, 0.0]])
    ce, m = bc_cross_entropy(logits, torch.tensor([1, 0]))
    assert ce.item() == pytest.approx((-math.log(0.75) - math.log(0.5)) / 2)
    assert m["accuracy"].item() == pytest.approx(1.0)  # argmax of a tie is the first


def test_advil_payoff_and_player_losses_by_hand():
    f_learner = torch.tensor([1.0, 3.0])  # mean 2
    f_expert = torch.tensor([0.0, 1.0])  # mean 0.5
    gap, _ = advil_gap(f_learner, f_expert)
    assert gap.item() == pytest.approx(1.5)
    f_loss, _ = advil_f_loss(f_learner, f_expert, penalty=0.25)
    assert f_loss.item() == pytest.approx(-1.5 + 0.25)  # the critic maximises the gap
    pi_act = torch.tensor([[0.5], [0.0]])
    expert_act = torch.tensor([[0.0], [1.0]])  # MSE (0.25 + 1) / 2 = 0.625
    pi_loss, m = advil_pi_loss(f_learner, pi_act, expert_act, mse_weight=0.2, regulariser=0.1)
    assert pi_loss.item() == pytest.approx(2.0 + 0.2 * 0.625 + 0.1)
    with_expert, _ = advil_pi_loss(f_learner, pi_act, expert_act, 0.2, 0.1, f_expert=f_expert)
    assert with_expert.item() == pytest.approx(1.5 + 0.2 * 0.625 + 0.1)


def test_advil_signs_move_each_player_the_right_way():
    # one gradient step on f_loss raises the gap; one on pi_loss lowers f at the policy's action
    f_l = torch.tensor([0.0, 0.0], requires_grad=True)
    f_e = torch.tensor([0.0, 0.0], requires_grad=True)
    loss, _ = advil_f_loss(f_l, f_e)
    loss.backward()
    assert (f_l.grad < 0).all() and (f_e.grad > 0).all()  # descent raises f_l, lowers f_e


def test_valuedice_objective_by_hand():
    nu_e, nu_next, nu_init = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 1.0]), torch.tensor([2.0, 4.0])
    j, _ = valuedice_objective(nu_e, nu_next, nu_init, gamma=0.5)
    # diff = [1, 1.5]; log((e + e^1.5) / 2) - (1 - 0.5) * 3
    assert j.item() == pytest.approx(math.log((math.e + math.e**1.5) / 2) - 1.5, rel=1e-6)
    nu_loss, pi_loss = valuedice_losses(j, penalty=0.3, regulariser=0.2)
    assert nu_loss.item() == pytest.approx(j.item() + 0.3)
    assert pi_loss.item() == pytest.approx(-j.item() + 0.2)
    assert log_mean_exp(torch.tensor([1000.0, 1000.0])).item() == pytest.approx(1000.0)  # stable


def test_valuedice_nonlinear_term_has_the_released_codes_gradient():
    # the release: sum(stop_grad(softmax(diff)) * diff); ours: log-mean-exp. Same gradient.
    diff = torch.tensor([0.3, -1.0, 2.0], requires_grad=True)
    (ours,) = torch.autograd.grad(log_mean_exp(diff), diff)
    torch.testing.assert_close(ours, torch.softmax(diff.detach(), 0))


def test_absorbing_transitions_by_hand():
    # two episodes: the first (2 steps) terminated, the second (1 step) truncated
    obs = np.array([[1.0], [2.0], [5.0]])
    nxt = np.array([[2.0], [3.0], [6.0]])
    acts = np.array([[0.1], [0.2], [0.5]])
    out = absorbing_transitions(obs, acts, nxt, np.array([False, True, False]))
    np.testing.assert_array_equal(out["obs"], [[1, 0], [2, 0], [0, 1], [5, 0]])
    # the terminal step leads to the absorbing state, which leads to itself with a zero action
    np.testing.assert_array_equal(out["next_obs"], [[2, 0], [0, 1], [0, 1], [6, 0]])
    np.testing.assert_allclose(out["acts"], [[0.1], [0.2], [0.0], [0.5]])
    assert out["obs_absorbing"].tolist() == [False, False, True, False]
    assert out["next_absorbing"].tolist() == [False, True, True, False]
    none = absorbing_transitions(obs, acts, nxt, np.zeros(3, bool))
    assert none["obs"].shape == (3, 2) and not none["next_absorbing"].any()


@pytest.mark.parametrize("stacked", [False, True])
def test_relu_mlp_mse_grads_equal_autograd(stacked):
    """The hand-written backward of BC's MSE gives autograd's loss and every gradient."""
    from moma.game.offline import relu_mlp_mse_grads

    g = torch.Generator().manual_seed(3)
    lead = (4,) if stacked else ()
    sizes = (5, 7, 6, 3)
    weights = [torch.randn(*lead, o, i, generator=g, dtype=torch.float64) for i, o in zip(sizes[:-1], sizes[1:])]
    biases = [torch.randn(*lead, o, generator=g, dtype=torch.float64) for o in sizes[1:]]
    x = torch.randn(*lead, 9, sizes[0], generator=g, dtype=torch.float64)
    y = torch.randn(*lead, 9, sizes[-1], generator=g, dtype=torch.float64)
    before = [t.clone() for t in (*weights, *biases, x, y)]
    loss, grads = relu_mlp_mse_grads(weights, biases, x, y)
    for t, b in zip((*weights, *biases, x, y), before):  # the inputs are left as they were
        assert torch.equal(t, b)

    params = [p.clone().requires_grad_(True) for pair in zip(weights, biases) for p in pair]
    h = x
    for i in range(len(weights)):
        w, b = params[2 * i], params[2 * i + 1]
        h = h @ w.transpose(-1, -2) + b.unsqueeze(-2)
        if i < len(weights) - 1:
            h = torch.relu(h)
    ref, _ = bc_mse_loss(h, y)
    ref_grads = torch.autograd.grad(ref.sum(), params)
    assert loss.shape == ref.shape
    torch.testing.assert_close(loss, ref.detach())
    assert len(grads) == len(ref_grads)
    for got, want in zip(grads, ref_grads):
        assert got.shape == want.shape
        torch.testing.assert_close(got, want)
