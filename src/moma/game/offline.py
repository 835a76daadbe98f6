"""Losses of the offline learners (off-policy Q moments), as pure functions of tensors.

Every function reduces over the batch (the last dimension of values, the second-to-last of
actions) and keeps any leading dimensions, so S networks trained side by side (stacked seeds,
``moma.algorithms.offline``) get S losses, one each. Each returns ``(loss, metrics)``.

Signs (STYLE.md): the payoff is written once as ``gap = learner_term - expert_term``; the critic
maximises it (``f_loss = -gap + penalty``) and the policy minimises it (``pi_loss = gap +
regulariser``).
"""

from __future__ import annotations

import math

import numpy as np
import torch

Metrics = dict[str, torch.Tensor]


# -- behavioural cloning's manual backward (the losses are moma.game.bc's) ----------------------


def relu_mlp_mse_grads(
    weights: list[torch.Tensor], biases: list[torch.Tensor], x: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """``bc_mse_loss(mlp(x), target)`` and its gradient for every weight and bias, written out.

    The MLP is ReLU with biases: h_0 = x, h_l = relu(h_{l-1} W_l^T + b_l), out = h_{L-1} W_L^T
    + b_L. Backward by hand: d out = 2 (out - target) / (B k), then per layer dW = dz^T h,
    db = sum_B dz, dh = dz W and dz = dh * [h > 0] below. The same numbers as autograd (tested
    to rounding) without building a graph: at batch 32 that bookkeeping is about a fifth of a BC
    step (1.25x the steps per CPU second without it). Weights (out, in) with x (B, in), or stacked (S, out, in) with x (S, B, in);
    returns the loss (one per network) and the gradients in (w_1, b_1, ..., w_L, b_L) order.
    """
    with torch.no_grad():
        hs = [x]
        last = len(weights) - 1
        for i, (w, b) in enumerate(zip(weights, biases)):
            z = torch.baddbmm(b.unsqueeze(-2), hs[-1], w.transpose(-1, -2)) if w.dim() == 3 else torch.addmm(b, hs[-1], w.t())
            hs.append(z.clamp_min_(0.0) if i < last else z)
        diff = hs[-1] - target
        loss = diff.pow(2).mean(dim=(-2, -1))
        dz = diff.mul_(2.0 / (diff.shape[-2] * diff.shape[-1]))
        grads: list[torch.Tensor] = []
        for i in range(last, -1, -1):
            h = hs[i]
            grads.append(dz.sum(-2))
            grads.append(dz.transpose(-1, -2) @ h)
            if i > 0:
                dz = (dz @ weights[i]).mul_(h > 0)
        grads.reverse()
    return loss, grads


# -- AdVIL (supplementary B.1, equation 4; Table 11) -------------------------------------------


def advil_gap(f_learner: torch.Tensor, f_expert: torch.Tensor) -> tuple[torch.Tensor, Metrics]:
    """Equation (4): E_{s ~ D_E}[f(s, pi(s))] - E_{(s, a) ~ D_E}[f(s, a)]. Both (..., B)."""
    learner, expert = f_learner.mean(-1), f_expert.mean(-1)
    gap = learner - expert
    return gap, {"f_learner": learner.detach(), "f_expert": expert.detach(), "gap": gap.detach()}


def advil_f_loss(
    f_learner: torch.Tensor, f_expert: torch.Tensor, penalty: torch.Tensor | float = 0.0
) -> tuple[torch.Tensor, Metrics]:
    """The critic maximises the gap: ``f_loss = -gap + penalty`` (the gradient penalty on
    interpolates, Table 11)."""
    gap, metrics = advil_gap(f_learner, f_expert)
    loss = -gap + penalty
    return loss, {**metrics, "f_loss": loss.detach()}


def advil_pi_loss(
    f_learner: torch.Tensor,
    pi_actions: torch.Tensor,
    expert_actions: torch.Tensor,
    mse_weight: float,
    regulariser: torch.Tensor | float = 0.0,
    f_expert: torch.Tensor | None = None,
) -> tuple[torch.Tensor, Metrics]:
    """The policy minimises the gap: ``pi_loss = gap + mse_weight * MSE(pi(s), a) + regulariser``.

    The expert term of the gap does not depend on pi, so it may be left out (``f_expert=None``,
    what AdVIL's released code does and what saves a critic pass); the gradient is the same.
    ``mse_weight``: Table 11's 0.2 (mean over batch and action dimensions, as the released code).
    """
    if f_expert is None:
        learner_term = f_learner.mean(-1)
        metrics: Metrics = {"f_learner": learner_term.detach()}
    else:
        learner_term, metrics = advil_gap(f_learner, f_expert)
    mse = ((pi_actions - expert_actions) ** 2).mean(dim=(-2, -1))
    loss = learner_term + mse_weight * mse + regulariser
    return loss, {**metrics, "mse": mse.detach(), "pi_loss": loss.detach()}


# -- ValueDICE (Kostrikov et al. 2019), off-policy as the paper's authors ran it ---------------


def log_mean_exp(x: torch.Tensor) -> torch.Tensor:
    """log (1/B) sum_i exp(x_i) over the last dimension, computed stably."""
    return torch.logsumexp(x, dim=-1) - math.log(x.shape[-1])


def valuedice_objective(
    nu_expert: torch.Tensor, nu_next: torch.Tensor, nu_init: torch.Tensor, gamma: float
) -> tuple[torch.Tensor, Metrics]:
    """J(pi, nu) = log E_{D_E}[exp(nu(s, a) - gamma nu(s', pi(s')))] - (1 - gamma) E[nu(s0, pi(s0))].

    nu_expert = nu(s, a) and nu_next = nu(s', a' ~ pi(s')) on expert transitions (..., B);
    nu_init = nu(s0, a0 ~ pi(s0)) on initial states (..., B0). The released code computes the
    first term as sum(stop_grad(softmax(diff)) * diff), which has this term's gradient; here it
    is the log-mean-exp itself, so the value is the objective. nu minimises J, pi maximises it.
    """
    diff = nu_expert - gamma * nu_next
    nonlinear = log_mean_exp(diff)
    linear = (1 - gamma) * nu_init.mean(-1)
    j = nonlinear - linear
    return j, {"objective": j.detach(), "nonlinear": nonlinear.detach(), "linear": linear.detach(),
               "nu_expert": nu_expert.mean(-1).detach()}


def valuedice_losses(
    objective: torch.Tensor, penalty: torch.Tensor | float = 0.0, regulariser: torch.Tensor | float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """``nu_loss = J + penalty`` (nu minimises J, with its gradient penalty) and
    ``pi_loss = -J + regulariser`` (pi maximises J, with orthogonal regularisation)."""
    return objective + penalty, -objective + regulariser


def absorbing_transitions(
    obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray, discrete: bool = False
) -> dict[str, np.ndarray]:
    """Add absorbing states (Kostrikov et al. 2019, DAC) to flat expert transitions.

    Every state gets an indicator dimension (0 for real states). A transition that ends its
    episode early (``terminated``: not a time-limit truncation) leads to the absorbing state
    (zeros with indicator 1) instead of its real s', and one transition (absorbing, zero action,
    absorbing) is added after it, so the absorbing state's value is learned like any other.
    Truncated endings keep their real s': the episode went on in truth.

    obs, next_obs: (N, d); acts: (N, k) or (N,); terminated: (N,) bool. Returns obs and
    next_obs (N', d + 1), acts (N', ...), obs_absorbing and next_absorbing (N',) bool.
    """
    obs = np.asarray(obs, dtype=np.float32).reshape(len(obs), -1)
    next_obs = np.asarray(next_obs, dtype=np.float32).reshape(len(next_obs), -1)
    terminated = np.asarray(terminated, dtype=bool)
    d = obs.shape[1]
    absorbing = np.zeros(d + 1, dtype=np.float32)
    absorbing[-1] = 1.0
    pad = lambda x: np.concatenate([x, np.zeros((len(x), 1), np.float32)], axis=1)  # noqa: E731
    obs_p, next_p = pad(obs), pad(next_obs)
    next_p[terminated] = absorbing
    ends = np.flatnonzero(terminated)
    # Insert one absorbing -> absorbing transition right after each terminal one.
    positions = ends + 1
    zero_act = np.zeros((len(ends), *acts.shape[1:]), dtype=acts.dtype)
    out_obs = np.insert(obs_p, positions, absorbing, axis=0)
    out_next = np.insert(next_p, positions, absorbing, axis=0)
    out_acts = np.insert(acts, positions, zero_act, axis=0) if len(ends) else acts.copy()
    flag_obs = out_obs[:, -1] > 0.5
    flag_next = out_next[:, -1] > 0.5
    return {"obs": out_obs, "acts": out_acts, "next_obs": out_next,
            "obs_absorbing": flag_obs, "next_absorbing": flag_next}
