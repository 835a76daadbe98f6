"""DAeQuIL's two players (supplementary B.3), as pure functions of tensors.

The on-policy Q game's payoff on round i's learner states s ~ d_{pi_i}:

    gap_i(pi, f) = E_s[f(m(s, pi(s)))] - E_s[f(m(s, pi_E(s)))]       (learner term - expert term)

1. The discriminator's best response: f_i = argmax_f gap_i(pi_i, f), with a gradient penalty
   (target 0, weight 5: Tables 12 and 14) so that f stays smooth:  f_loss = -gap + penalty.
2. The policy's follow-the-regularised-leader step on the losses of every round so far:
   pi_loss = sum_i gap_i(pi, f_i) + bc_weight * l_BC(pi) (the BC term on the first round's expert
   data). The expert terms do not depend on pi; they are kept so that the logged loss is the gap.

The rounds' discriminators are evaluated batched: their weights are stacked along a leading round
axis and one ``baddbmm`` per layer evaluates all of them on all of their rounds' samples
(``moma.nets.stacked_mlp``), where the authors' code called them one sample at a time.
"""

from __future__ import annotations

from typing import Callable

import torch

from moma.game.penalties import gradient_penalty

def discriminator_loss(
    f: Callable[[torch.Tensor], torch.Tensor],
    learner_moments: torch.Tensor,
    expert_moments: torch.Tensor,
    gp_weight: float,
    gp_target: float = 0.0,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """f's loss for one round: -(E[f(m_learner)] - E[f(m_expert)]) + gradient penalty.

    learner_moments, expert_moments: (batch, dim) moments m(s, pi_i(s)) and m(s, pi_E(s)) at the
    same states. The penalty is taken at the expert and the learner points together (one mean
    over both sets, the paper's "at the expert and the learner points").
    """
    learner_term = f(learner_moments).mean()
    expert_term = f(expert_moments).mean()
    gap = learner_term - expert_term
    penalty, pen_metrics = gradient_penalty(f, torch.cat([expert_moments, learner_moments]), gp_target, gp_weight)
    f_loss = -gap + penalty
    return f_loss, {
        "f_loss": f_loss.detach(),
        "f_gap": gap.detach(),
        "f_learner": learner_term.detach(),
        "f_expert": expert_term.detach(),
        **{f"f_{k}": v for k, v in pen_metrics.items()},
    }


def ftrl_policy_loss(
    f_values_learner: torch.Tensor,
    f_values_expert: torch.Tensor,
    bc_loss: torch.Tensor,
    bc_weight: float,
    round_weights: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The policy's FTRL loss: the weighted sum over rounds of the per-round gap, plus bc_weight * BC.

    f_values_learner: (rounds, batch) f_i(m(s, pi(s))) on a batch of round i's states (row i),
    differentiable in the policy. f_values_expert: (rounds, batch) f_i(m(s, pi_E(s))) at the same
    states (constant in pi). bc_loss: the scalar BC term on the first round's expert data.
    round_weights: (rounds,) weight of each round's gap; None weighs every round 1 (the sum).
    """
    learner_means = f_values_learner.mean(dim=1)
    expert_means = f_values_expert.detach().mean(dim=1)
    if round_weights is not None:
        round_weights = torch.as_tensor(round_weights, dtype=learner_means.dtype, device=learner_means.device)
        if round_weights.shape != learner_means.shape:
            raise ValueError(f"round_weights has shape {tuple(round_weights.shape)}, expected ({len(learner_means)},)")
        learner_means, expert_means = learner_means * round_weights, expert_means * round_weights
    learner_term = learner_means.sum()
    expert_term = expert_means.sum()
    gap = learner_term - expert_term
    pi_loss = gap + bc_weight * bc_loss
    return pi_loss, {
        "pi_loss": pi_loss.detach(),
        "pi_gap": gap.detach(),
        "pi_gap_last_round": (f_values_learner[-1].mean() - f_values_expert[-1].mean()).detach(),
        "bc_loss": bc_loss.detach(),
    }
