"""The online learners' rewards against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from moma.game.online import (
    EXPERT_ROUND,
    adril_rewards,
    adril_weights,
    gail_discriminator_loss,
    gail_reward,
    gaussian_kernel_rewards,
    sqil_rewards,
)

E = EXPERT_ROUND


def test_adril_equation_5_by_hand():
    # 2 expert rows, rounds 0 (3 rows) and 1 (2 rows) done, round 2 (1 row) running.
    rounds = np.array([E, E, 0, 0, 0, 1, 1, 2])
    r = adril_rewards(rounds, current_round=2)
    # |D_E| = 2 -> +1/2; |D̄_2| = 5 rows of rounds 0 and 1 -> -1/5; the current round -> 0.
    np.testing.assert_allclose(r, [0.5, 0.5, -0.2, -0.2, -0.2, -0.2, -0.2, 0.0], rtol=1e-6)
    assert r.dtype == np.float32


def test_adril_scale_and_round_progression():
    rounds = np.array([E, E, E, E, 0, 0, 1, 1])
    # round 1: only round 0 (2 rows) is past; scale |D_E| = 4 makes expert rows 1.
    np.testing.assert_allclose(adril_rewards(rounds, 1, scale=4.0), [1, 1, 1, 1, -2, -2, 0, 0])
    # round 2: rounds 0 and 1 (4 rows) are past -> -4/4.
    np.testing.assert_allclose(adril_rewards(rounds, 2, scale=4.0), [1, 1, 1, 1, -1, -1, -1, -1])


def test_adril_first_round_has_no_penalty():
    r = adril_rewards(np.array([E, E, E, 0, 0]), current_round=0)
    np.testing.assert_allclose(r, [1 / 3, 1 / 3, 1 / 3, 0, 0], rtol=1e-6)


def test_adril_counts_given_explicitly_override_the_array():
    # The buffer passes |D_E| and |D̄_k| when its rows live in separate arrays.
    r = adril_rewards(np.array([0, 1, 3]), current_round=3, n_expert=10, n_past=4)
    np.testing.assert_allclose(r, [-0.25, -0.25, 0.0])
    np.testing.assert_allclose(adril_rewards(np.array([E]), 3, n_expert=10, n_past=4), [0.1])


def test_adril_rounds_weighting_by_hand():
    rounds = np.array([E, 0, 1, 2, 3])
    # expert +1, earlier rounds -1/k, current round 0 (k = 3)
    np.testing.assert_allclose(adril_rewards(rounds, 3, weighting="rounds"), [1, -1 / 3, -1 / 3, -1 / 3, 0], rtol=1e-6)
    assert adril_weights(5, 0, 0, "rounds") == (1.0, 0.0)
    with pytest.raises(ValueError, match="weighting"):
        adril_weights(5, 1, 1, "bogus")


def authors_sample_rewards(tags, buffer_iter, n_learner, n_expert_trajs):
    """The arithmetic of the authors' AdRILReplayBuffer._get_samples (standard sampling): expert rows
    carry the tag -1, learner rows the env wrapper's iteration when they were collected."""
    tags = np.asarray(tags, dtype=float)
    learner, expert = tags >= 0, tags < 0
    past = learner & (tags < buffer_iter)
    r = np.where(past, -1.0, 0.0)
    if buffer_iter > 0:
        r = r / n_learner
    return np.where(expert, 1.0 / n_expert_trajs, r)


def test_adril_authors_weighting_matches_the_authors_loop_round_by_round():
    # Their loop: learn(1250) once per round j = 1, 2, ...; during round j the wrapper tags rows with
    # its iteration (0 in round 1, j from round 2 on: set_iter(j + 1) after round j), and the buffer
    # has iter = j - 1 and N_learner = the episodes completed so far (one 1000-step episode a round).
    # moma's round k is their round k + 1.
    n_trajectories = 5
    for k in range(7):
        moma_rounds = np.array([E, E] + [r for r in range(k + 1) for _ in range(2)])
        tags = np.array([-1, -1] + [(0 if r == 0 else r + 1) for r in range(k + 1) for _ in range(2)])
        expected = authors_sample_rewards(tags, buffer_iter=k, n_learner=k, n_expert_trajs=n_trajectories)
        got = adril_rewards(moma_rounds, k, n_expert=n_trajectories, n_past=k, weighting="authors")
        np.testing.assert_allclose(got, expected, rtol=1e-6, err_msg=f"round {k}")
    # round 3: rounds 0 and 1 penalised (-1/3), round 2 (just finished) and 3 (current) at 0
    np.testing.assert_allclose(adril_rewards(np.array([E, 0, 1, 2, 3]), 3, n_expert=5, n_past=3, weighting="authors"),
                               [0.2, -1 / 3, -1 / 3, 0, 0], rtol=1e-6)
    with pytest.raises(ValueError, match="trajectories"):
        adril_rewards(np.array([E, 0]), 1, weighting="authors")


def test_sqil_labels():
    np.testing.assert_array_equal(sqil_rewards(np.array([E, 0, 3, E])), [1, 0, 0, 1])


def test_gaussian_kernel_by_hand():
    x = torch.tensor([[0.0]])
    expert = torch.tensor([[0.0], [1.0]])
    learner = torch.tensor([[2.0]])
    r = gaussian_kernel_rewards(x, expert, learner, bandwidth=1.0)
    expected = 0.5 * (1.0 + math.exp(-0.5)) - math.exp(-2.0)
    assert r.item() == pytest.approx(expected, rel=1e-6)
    # no earlier rounds yet: no penalty
    r0 = gaussian_kernel_rewards(x, expert, learner[:0], bandwidth=1.0)
    assert r0.item() == pytest.approx(0.5 * (1.0 + math.exp(-0.5)), rel=1e-6)


def test_gaussian_kernel_tends_to_the_indicator():
    # With a tiny bandwidth each row meets only itself: equation (5) under the indicator kernel.
    gen = torch.Generator().manual_seed(0)
    expert, learner = torch.randn(4, 3, generator=gen), torch.randn(5, 3, generator=gen)
    rows = torch.cat([expert, learner])
    r = gaussian_kernel_rewards(rows, expert, learner, bandwidth=1e-3, chunk=3)
    expected = adril_rewards(np.array([E] * 4 + [0] * 5), current_round=1)
    np.testing.assert_allclose(r.numpy(), expected, atol=1e-6)


def test_gail_discriminator_loss_by_hand():
    zero = torch.zeros(4)
    loss, metrics = gail_discriminator_loss(zero, zero)
    assert loss.item() == pytest.approx(2 * math.log(2), rel=1e-6)  # -log(1/2) twice
    assert metrics["disc_expert_d"] == pytest.approx(0.5)
    # a discriminator right on both halves has a small loss and full accuracy
    good, m = gail_discriminator_loss(torch.full((4,), 5.0), torch.full((4,), -5.0))
    assert good.item() == pytest.approx(2 * math.log1p(math.exp(-5.0)), rel=1e-5)
    assert m["disc_expert_acc"] == 1.0 and m["disc_learner_acc"] == 1.0


def test_gail_loss_signs():
    # Raising the expert logits and lowering the learner's lowers the loss (D = P(expert)).
    e, l = torch.zeros(3, requires_grad=True), torch.zeros(3, requires_grad=True)
    loss, _ = gail_discriminator_loss(e, l)
    loss.backward()
    assert (e.grad < 0).all() and (l.grad > 0).all()


def test_gail_reward_sign():
    logits = torch.tensor([-5.0, 0.0, 5.0])
    r = gail_reward(logits)
    # -log(1 - D): log 2 at D = 1/2, >= 0, and larger where D says "expert"
    assert r[1].item() == pytest.approx(math.log(2))
    assert (r >= 0).all() and r[0] < r[1] < r[2]
    np.testing.assert_allclose(r.numpy(), -np.log(1 - torch.sigmoid(logits).numpy()), rtol=1e-5)
