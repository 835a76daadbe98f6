"""DAgger: its supervised losses by hand, reproducibility, and (slow) reaching the expert on CartPole."""

from tests.algorithms.rounds import run_rounds
import math

import numpy as np
import pytest
import torch

from moma.algorithms import dagger
from moma.algorithms.interactive import RoundData
from moma.errors import ConfigError

FOREST = "moma/Forest-v0"


def _round(obs, actions, r=0):
    obs = np.asarray(obs, dtype=np.float32)
    return RoundData(obs=obs, full_obs=None, learner_actions=None, expert_actions=np.asarray(actions), round=r,
                     returns=np.zeros(1))


def _zero_last_layer(policy):
    with torch.no_grad():
        policy.net[-1].weight.zero_()
        policy.net[-1].bias.zero_()


def test_mse_is_taken_in_the_unit_action_space_by_hand():
    first = _round([[50.0, 0.0, math.pi / 2, 0.0], [40.0, 10.0, 1.0, 1.0]], [[math.pi / 2], [0.5]])
    learner = dagger.DAggerCore(dagger.DAgger.config_for(FOREST), FOREST, first)
    _zero_last_layer(learner.policy)  # unit action 0: heading pi / 2
    obs = torch.tensor(first.obs)
    # targets pi (unit 1) and pi / 4 (unit -0.5): ((0 - 1)^2 + (0 + 0.5)^2) / 2 = 0.625
    loss, _ = learner.supervised_loss(obs, torch.tensor([[math.pi], [math.pi / 4]]))
    assert loss.item() == pytest.approx(0.625, rel=1e-6)


def test_linear_head_keeps_its_gradient_past_the_bounds_and_acts_inside_them():
    first = _round([[50.0, 0.0, math.pi / 2, 0.0]], [[math.pi / 2]])
    obs = torch.tensor(first.obs)
    losses = {}
    for squash in ("tanh", "none"):
        learner = dagger.DAggerCore(dagger.DAgger.config_for(FOREST, squash=squash), FOREST, first)
        _zero_last_layer(learner.policy)
        with torch.no_grad():
            learner.policy.net[-1].bias.fill_(3.0)  # unit action 3 (none) or tanh(3) (tanh), target unit 0
        loss, _ = learner.supervised_loss(obs, torch.tensor([[math.pi / 2]]))
        loss.backward()
        losses[squash] = (loss.item(), learner.policy.net[-1].bias.grad.item())
        heading = math.pi if squash == "none" else math.pi / 2 * (1 + math.tanh(3.0))  # none: clipped to the bound
        assert learner.policy.act(first.obs[0]) == pytest.approx([heading], rel=1e-6)
    assert losses["none"] == pytest.approx((9.0, 6.0))  # (3 - 0)^2 and its derivative 2 * 3
    t = math.tanh(3.0)
    assert losses["tanh"] == pytest.approx((t**2, 2 * t * (1 - t**2)), rel=1e-5)  # the saturated head: gradient 0.02
    with pytest.raises(ConfigError, match="squash must be"):
        dagger.Config(squash="sigmoid")


def test_cross_entropy_on_discrete_actions_by_hand():
    first = _round(np.zeros((2, 4)), np.array([0, 1]))
    learner = dagger.DAggerCore(dagger.DAgger.config_for("CartPole-v1"), "CartPole-v1", first)
    _zero_last_layer(learner.policy)  # uniform over 2 actions: log 2
    loss, metrics = learner.supervised_loss(torch.zeros(2, 4), torch.tensor([0, 1]))
    assert loss.item() == pytest.approx(math.log(2.0), rel=1e-6)


def test_presets_and_config_errors():
    assert dagger.DAgger.config_for(FOREST).updates_per_round == 5_000  # Table 15
    assert dagger.DAgger.config_for("moma/LunarLanderTruncated-v3").updates_per_round == 10_000  # Table 13
    with pytest.raises(ConfigError, match="beta must be in"):
        dagger.Config(beta=2.0)
    with pytest.raises(ConfigError, match="loss must be"):
        dagger.Config(bc_loss="hinge")
    with pytest.raises(ConfigError, match="does not fit"):
        dagger.DAggerCore(dagger.DAgger.config_for(FOREST, bc_loss="ce"), FOREST, _round([[50.0, 0.0, 1.0, 0.0]], [[1.0]]))


def test_same_seed_same_numbers_other_seed_other_numbers():
    cfg = dagger.DAgger.config_for(FOREST, rounds=2, updates_per_round=50, trajs_per_round=1, eval_episodes=1)
    a = run_rounds(dagger.DAgger, FOREST, cfg, seed=4, progress=False, log=None)
    b = run_rounds(dagger.DAgger, FOREST, cfg, seed=4, progress=False, log=None)
    c = run_rounds(dagger.DAgger, FOREST, cfg, seed=5, progress=False, log=None)
    assert [e["mean"] for e in a.evals] == [e["mean"] for e in b.evals]
    for (k, v), w in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert torch.equal(v, w), k
    assert not torch.equal(a.policy.net[0].weight, c.policy.net[0].weight)
    # round 0 rolled out the demonstrator, round 1 the learner; each labelled by the demonstrator
    assert a.aggregate.round_ids == [0, 1] and a.aggregate.rounds[0].beta == 1.0 and a.aggregate.rounds[1].beta == 0.0


@pytest.mark.slow
def test_dagger_reaches_the_expert_on_cartpole():
    from moma.evaluation import evaluate

    from .test_interactive import cartpole_expert

    expert_j = evaluate(cartpole_expert, "CartPole-v1", n_episodes=10).mean
    cfg = dagger.DAgger.config_for("CartPole-v1", rounds=4, updates_per_round=2_000, trajs_per_round=5)
    result = run_rounds(dagger.DAgger, "CartPole-v1", cfg, seed=0, expert=cartpole_expert, progress=False, log=None)
    assert expert_j == 500.0
    assert result.evals[-1]["mean"] >= 0.95 * expert_j, [e["mean"] for e in result.evals]
