"""DAeQuIL: the policy's FTRL loss on hand-made discriminators, the best response, aggregation
with one discriminator per round, reproducibility."""

from tests.algorithms.rounds import run_rounds
import math

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from moma.algorithms import daequil
from moma.algorithms.interactive import Aggregate, RoundData
from moma.errors import ConfigError
from moma.nets import stack_mlps

FOREST = "moma/Forest-v0"


def _round(obs, actions, r):
    obs = np.asarray(obs, dtype=np.float32)
    return RoundData(obs=obs, full_obs=None, learner_actions=None, expert_actions=np.asarray(actions, dtype=np.float32),
                     round=r, returns=np.zeros(1))


def _linear(weights):
    layer = nn.Linear(len(weights), 1)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([weights]))
        layer.bias.zero_()
    return nn.Sequential(layer)


def test_policy_loss_on_hand_made_discriminators():
    # Forest moments (crash from the perception bit): (bit, x/100, y/100, theta/pi, bit, |a - theta|).
    cfg = daequil.DAeQuIL.config_for(FOREST, forest_crash="bit")
    r0 = _round([[50.0, 20.0, math.pi / 2, 0.0]], [[math.pi / 4]], 0)
    r1 = _round([[30.0, 40.0, math.pi / 4, 1.0]], [[3 * math.pi / 4]], 1)
    learner = daequil.DAeQuILCore(cfg, FOREST, r0)
    with torch.no_grad():  # the policy proposes heading pi / 2 everywhere (unit action 0)
        learner.policy.net[-1].weight.zero_()
        learner.policy.net[-1].bias.zero_()
    # f_0 = |a - theta|; f_1 = 2 |a - theta| + crash
    layers = stack_mlps([_linear([0, 0, 0, 0, 0, 1.0]), _linear([1.0, 0, 0, 0, 0, 2.0])])
    batches = [learner.round_moments(r) for r in (r0, r1)]
    bc_obs, bc_actions = torch.tensor(r0.obs), torch.tensor(r0.expert_actions)
    loss, m = learner.policy_loss(batches, layers, bc_obs, bc_actions)
    # round 0: learner |pi/2 - pi/2| = 0, expert pi/4: gap -pi/4.
    # round 1: learner 2 (pi/4) + 1, expert 2 (pi/2) + 1: gap -pi/2.
    # BC (MSE in unit actions): (0 - (-0.5))^2 = 0.25, scaled by Table 14's 5e-2.
    assert m["pi_gap"].item() == pytest.approx(-3 * math.pi / 4, rel=1e-5)
    assert m["bc_loss"].item() == pytest.approx(0.25, rel=1e-5)
    assert loss.item() == pytest.approx(-3 * math.pi / 4 + 0.05 * 0.25, rel=1e-5)


def test_pairwise_bc_pulls_to_the_batch_mean_label():
    # Two states labelled pi / 4 and pi (units -0.5 and 1); the policy proposes different headings at them.
    r0 = _round([[50.0, 20.0, math.pi / 2, 0.0], [40.0, 30.0, math.pi / 2, 1.0]], [[math.pi / 4], [math.pi]], 0)
    torch.manual_seed(0)  # the core's initial weights come from the global generator: fixed, whatever ran before
    pairwise = daequil.DAeQuILCore(daequil.DAeQuIL.config_for(FOREST), FOREST, r0)  # the preset
    per_sample = daequil.DAeQuILCore(daequil.DAeQuIL.config_for(FOREST, bc_loss="mse"), FOREST, r0)
    per_sample.policy.load_state_dict(pairwise.policy.state_dict())
    obs, actions = torch.tensor(r0.obs), torch.tensor(r0.expert_actions)
    with torch.no_grad():
        p = pairwise.policy.unit_action(pairwise.policy(pairwise.policy.prepare(obs)))[:, 0].tolist()
    assert abs(p[0] - p[1]) > 1e-3  # the two predictions differ, so the two losses do
    labels = [-0.5, 1.0]
    by_hand_pairs = sum((pi - t) ** 2 for pi in p for t in labels) / 4
    by_hand_samples = ((p[0] - labels[0]) ** 2 + (p[1] - labels[1]) ** 2) / 2
    assert pairwise.bc_loss(obs, actions).item() == pytest.approx(by_hand_pairs, rel=1e-4)
    assert per_sample.bc_loss(obs, actions).item() == pytest.approx(by_hand_samples, rel=1e-4)
    # a cloned round 0 (first_round="bc") regresses each label, whatever the FTRL step's BC term
    assert pairwise.bc_loss(obs, actions, per_sample=True).item() == pytest.approx(by_hand_samples, rel=1e-4)
    with pytest.raises(ConfigError, match="does not fit the categorical policy"):
        daequil.DAeQuILCore(daequil.Config(bc_loss="mse-pairwise"), "CartPole-v1", _round(np.zeros((1, 4)), np.zeros(1), 0))


def test_state_weighting_by_hand():
    # Round 0 (50 expert states, BC only), rounds 1 and 2 with 30 and 20 states: N = 100.
    learner = daequil.DAeQuILCore(daequil.DAeQuIL.config_for(FOREST, round_weighting="states"), FOREST,
                              _round(np.zeros((50, 4)), np.zeros((50, 1)), 0))
    weights, bc = learner.ftrl_weights([30, 20], n_first=50, n_total=100)
    assert weights.tolist() == pytest.approx([0.3, 0.2])
    assert bc == pytest.approx(0.05 * 0.5)  # Table 14's 5e-2 times |D_0| / N
    plain = daequil.DAeQuILCore(daequil.DAeQuIL.config_for(FOREST, round_weighting="rounds"), FOREST, _round(np.zeros((50, 4)), np.zeros((50, 1)), 0))
    assert plain.ftrl_weights([30, 20], n_first=50, n_total=100) == (None, 0.05)


def test_a_cloned_first_round_has_no_discriminator():
    cfg = daequil.DAeQuIL.config_for(FOREST, rounds=2, updates_per_round=10, f_updates_per_round=10, trajs_per_round=1, eval_episodes=1,
                             first_round="bc", first_round_updates=7, round_weighting="states")
    result = run_rounds(daequil.DAeQuIL, FOREST, cfg, seed=0, progress=False, log=None)
    assert sorted(result.trainer.discriminators) == [1]  # round 0 cloned the expert, round 1 has its f
    assert result.aggregate.round_ids == [0, 1]
    with pytest.raises(ConfigError, match="first_round must be"):
        daequil.Config(first_round="dagger")
    with pytest.raises(ConfigError, match="round_weighting must be"):
        daequil.Config(round_weighting="uniform")


def test_discrete_moments_use_probabilities_and_one_hot_labels():
    first = _round(np.zeros((2, 4)), [0, 1], 0)
    first = dataclasses.replace(first, expert_actions=np.array([0, 1]))
    learner = daequil.DAeQuILCore(daequil.DAeQuIL.config_for("CartPole-v1"), "CartPole-v1", first)
    with torch.no_grad():
        learner.policy.net[-1].weight.zero_()
        learner.policy.net[-1].bias.zero_()
    obs, m_obs, expert_m = learner.round_moments(first)
    assert expert_m[:, 4:].tolist() == [[1.0, 0.0], [0.0, 1.0]]
    from moma.algorithms.interactive import action_representation

    learner_m = learner.moments(m_obs, action_representation(learner.policy, obs))
    assert learner_m[:, 4:].tolist() == [[0.5, 0.5], [0.5, 0.5]]


def test_the_best_response_increases_its_objective():
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((512, 4)).astype(np.float32)
    data = _round(obs, (obs[:, 2] > 0).astype(np.int64), 0)
    data = dataclasses.replace(data, expert_actions=(obs[:, 2] > 0).astype(np.int64))
    learner = daequil.DAeQuILCore(daequil.DAeQuIL.config_for("CartPole-v1", f_updates_per_round=200), "CartPole-v1", data, seed=0)
    obs_t, m_obs, expert_m = learner.round_moments(data)
    from moma.algorithms.interactive import action_representation

    with torch.no_grad():
        learner_m = learner.moments(m_obs, action_representation(learner.policy, obs_t))
        f0 = learner.new_discriminator(0)
        before = (f0(learner_m).mean() - f0(expert_m).mean()).item()
    f, metrics = learner.fit_discriminator(data)
    # the gradient penalty (weight 5, target 0) keeps f's slope, and so the gap, small: ask for
    # a clear increase over the fresh network's gap, not for a large one
    assert metrics["f_gap_round"] > max(before, 0.0) + 0.02, (before, metrics["f_gap_round"])
    assert not any(p.requires_grad for p in f.parameters())  # frozen once fit


def test_every_round_keeps_its_discriminator_and_the_cap_drops_both():
    # round 0 with its own f (the forest preset clones round 0 instead: see the cloned-round test)
    cfg = daequil.DAeQuIL.config_for(FOREST, rounds=3, updates_per_round=10, f_updates_per_round=10, trajs_per_round=1, eval_episodes=1, first_round="ftrl")
    result = run_rounds(daequil.DAeQuIL, FOREST, cfg, seed=0, progress=False, log=None)
    assert result.aggregate.round_ids == [0, 1, 2]
    assert sorted(result.trainer.discriminators) == [0, 1, 2]
    assert len({id(f) for f in result.trainer.discriminators.values()}) == 3
    small = daequil.DAeQuIL.config_for(FOREST, rounds=3, updates_per_round=5, f_updates_per_round=5, trajs_per_round=2, eval_episodes=1,
                               max_samples=len(result.aggregate.rounds[0]) + 1, first_round="ftrl")
    capped = run_rounds(daequil.DAeQuIL, FOREST, small, seed=0, progress=False, log=None)
    assert capped.aggregate.round_ids[0] == 0 and 1 not in capped.aggregate.round_ids
    assert sorted(capped.trainer.discriminators) == capped.aggregate.round_ids


def test_same_seed_same_numbers():
    cfg = daequil.DAeQuIL.config_for(FOREST, rounds=2, updates_per_round=15, f_updates_per_round=15, trajs_per_round=1, eval_episodes=1,
                             first_round_updates=15)
    a = run_rounds(daequil.DAeQuIL, FOREST, cfg, seed=2, progress=False, log=None)
    b = run_rounds(daequil.DAeQuIL, FOREST, cfg, seed=2, progress=False, log=None)
    assert [e["mean"] for e in a.evals] == [e["mean"] for e in b.evals]
    for k, v in a.policy.state_dict().items():
        assert torch.equal(v, b.policy.state_dict()[k]), k
    for r in a.trainer.discriminators:
        for p, q in zip(a.trainer.discriminators[r].parameters(), b.trainer.discriminators[r].parameters()):
            assert torch.equal(p, q)


def test_presets_and_config_errors():
    cfg = daequil.DAeQuIL.config_for(FOREST)
    assert (cfg.updates_per_round, cfg.bc_weight, tuple(cfg.f_hidden)) == (2_000, 5e-2, (32, 32))  # Table 14, Appendix D
    assert (cfg.bc_loss, cfg.round_weighting, cfg.first_round, cfg.first_round_updates) == (
        "mse-pairwise", "states", "bc", 5_000)  # as the authors' forest code
    assert (lander_defaults := daequil.DAeQuIL.config_for("moma/LunarLanderTruncated-v3")).round_weighting == "rounds"
    assert (lander_defaults.first_round, lander_defaults.bc_loss) == ("ftrl", "auto")
    lander = daequil.DAeQuIL.config_for("moma/LunarLanderTruncated-v3")
    assert (lander.updates_per_round, lander.f_updates_per_round, lander.gp_weight, lander.bc_weight) == (3_000, 1_000, 5.0, 1.0)  # Table 12
    with pytest.raises(ConfigError, match="forest_crash must be"):
        daequil.Config(forest_crash="maybe")
    with pytest.raises(ConfigError, match="forest_units must be"):
        daequil.Config(forest_units="feet")
    assert daequil.make_moments(daequil.Config(forest_units="metres"), FOREST, 4, 1).units == "metres"
    with pytest.raises(ConfigError, match="moments must be"):
        daequil.Config(moments="reward")
    with pytest.raises(ConfigError, match="bc_loss must be auto, ce, mse or mse-pairwise"):
        daequil.Config(bc_loss="l1")
