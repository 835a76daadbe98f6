"""Behavioural cloning's losses, one family for every learner that clones (BC, and the BC terms of
DAgger and DAeQuIL), as pure functions of tensors.

Two scales, kept apart by name because they give different numbers:

- the offline learners' (``bc_mse_loss``, ``bc_gaussian_nll``, ``bc_cross_entropy``): reduce over
  the batch and keep any leading dimension (S stacked networks get S losses) and return
  ``(loss, metrics)``; MSE averages the action dimensions (Tables 6 and 7);
- the interactive learners' (``squared_error``, ``mse_pairwise``, ``cross_entropy``): one scalar,
  the squared error summed over action dimensions (Appendix D).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

Metrics = dict[str, torch.Tensor]


# -- the offline learners (Tables 6 and 7) ------------------------------------------------------


def bc_mse_loss(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, Metrics]:
    """Mean squared error between predicted and expert actions (both in [-1, 1] units),
    averaged over the batch and the action dimensions. pred, target: (..., B, act_dim)."""
    loss = ((pred - target) ** 2).mean(dim=(-2, -1))
    return loss, {"mse": loss.detach()}


def bc_gaussian_nll(mean: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, Metrics]:
    """Negative log-likelihood of the expert actions under N(mean, exp(log_std)^2), summed over
    action dimensions and averaged over the batch (imitation's BC on SB3's Gaussian policy).
    mean, target: (..., B, act_dim); log_std: (..., act_dim), state-independent."""
    log_std = log_std.unsqueeze(-2)
    z = (target - mean) * torch.exp(-log_std)
    nll = (0.5 * z**2 + log_std + 0.5 * math.log(2 * math.pi)).sum(-1).mean(-1)
    return nll, {"nll": nll.detach(), "mse": ((mean - target) ** 2).mean(dim=(-2, -1)).detach()}


def bc_cross_entropy(logits: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, Metrics]:
    """Cross-entropy of discrete expert actions. logits: (..., B, n); target: (..., B) int64."""
    logp = torch.log_softmax(logits, dim=-1)
    nll = -logp.gather(-1, target.unsqueeze(-1)).squeeze(-1).mean(-1)
    accuracy = (logits.argmax(-1) == target).float().mean(-1)
    return nll, {"cross_entropy": nll.detach(), "accuracy": accuracy.detach()}


# -- the interactive learners (Appendix D) --------------------------------------------------------


def cross_entropy(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Discrete BC of the interactive learners: mean cross-entropy of (batch, n_actions) logits
    against (batch,) integer actions (``torch.nn.functional.cross_entropy``)."""
    return F.cross_entropy(logits, actions.long().reshape(-1))


def squared_error(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Continuous BC of the interactive learners: mean over the batch of the squared error summed
    over action dimensions (DAgger's and DAeQuIL's scale; ``bc_mse_loss`` averages the dimensions)."""
    return ((predicted - target.reshape(predicted.shape)) ** 2).sum(-1).mean()


def mse_pairwise(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Continuous BC over every (prediction, label) pair of the batch: mean_ij ||p_i - t_j||^2.

    It equals mean_i ||p_i - t_bar||^2 + mean_j ||t_j - t_bar||^2 (t_bar the batch's mean label):
    every prediction is pulled to the batch's mean label, whatever its state, and not to its own
    label. This is what the authors' forest code computes, a (32, 1) prediction minus a (32,) label
    broadcasting to all 32 x 32 pairs. As a regulariser for DAeQuIL it keeps the policy near the
    expert's average action without regressing each state's label, so it does not bring back the
    conditional-mean action (flying into the tree) that DAeQuIL's moments are there to avoid.
    """
    target = target.reshape(predicted.shape)
    return ((predicted[:, None, :] - target[None, :, :]) ** 2).sum(-1).mean()
