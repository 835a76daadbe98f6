"""The rewards of the online learners (reward moments): pure functions, vectorised, no loops.

- AdRIL (supplementary B.2, equation 5): the cost a policy minimises at round k is
  ``C = (1/|D̄_k|) Σ_{D̄_k} K(x, ·) - (1/|D_E|) Σ_{D_E} K(x, ·)``, with D̄_k all the learner data of
  the rounds before k and D_E the expert data. The reward of a stored row x is ``-C(x)``.
  Under the indicator kernel K(x, y) = 1[x = y] (each continuous (s, a) meets only itself) it is
  ``+1/|D_E|`` for expert rows, ``-1/|D̄_k|`` for rows of earlier rounds, 0 for the current round.
  ``adril_rewards`` computes it over a whole buffer from each row's round; ``gaussian_kernel_rewards``
  is the relaxation B.2 allows for continuous spaces.
- SQIL (Reddy et al. 2019): expert rows 1, learner rows 0 (``sqil_rewards``).
- GAIL (Ho and Ermon 2016): a discriminator D(s, a) = sigmoid(logit), the probability that (s, a)
  is the expert's, trained by logistic regression (``gail_discriminator_loss``); the generator's
  reward is ``-log(1 - D) = softplus(logit)`` (``gail_reward``).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

#: The round recorded for expert rows (learner rounds are 0, 1, 2, ...).
EXPERT_ROUND = -1

WEIGHTINGS = ("count", "rounds", "authors")

#: How an imitation replay buffer mixes a batch (``moma.algorithms.replay.ImitationReplayBuffer``):
#: uniformly over expert and learner rows ("standard"), or a fixed share of expert rows ("balanced").
SAMPLINGS = ("standard", "balanced")


def adril_weights(n_expert: int, n_past: int, current_round: int, weighting: str = "count") -> tuple[float, float]:
    """(w_E, w_L): the reward of an expert row and the penalty of a row of an earlier round.

    ``weighting="count"`` is equation (5): w_E = 1/|D_E|, w_L = 1/|D̄_k| (rows of earlier rounds).
    ``weighting="authors"`` is what the authors' released code computes (gkswamy98/pillbox,
    learners/adril.py, ``AdRILReplayBuffer._get_samples``): the same two fractions with
    trajectories for rows, w_E = 1/(expert trajectories) and w_L = 1/(learner episodes completed
    so far); the caller passes those two counts as ``n_expert`` and ``n_past``. Relative to an
    expert row a past row weighs N_E/k at round k (one 1000-step episode a round), against
    equation (5)'s |D_E|/(1250 k) = 0.8 N_E/k.
    ``weighting="rounds"``: w_E = 1 and w_L = 1/k, a weaker penalty (N_E times weaker than the
    authors' code); the learners multiply it by ``reward_scale`` (|D_E| by default, so expert rows
    get |D_E| there). All are 0-safe: with nothing earlier w_L is 0.
    """
    if weighting in ("count", "authors"):
        w_e = 1.0 / n_expert if n_expert > 0 else 0.0
        w_l = 1.0 / n_past if n_past > 0 else 0.0
    elif weighting == "rounds":
        w_e = 1.0
        w_l = 1.0 / current_round if current_round > 0 else 0.0
    else:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    return w_e, w_l


def penalised(rounds: np.ndarray, current_round: int, weighting: str = "count") -> np.ndarray:
    """Which learner rows count as earlier rounds' data at round ``current_round`` (bool, like ``rounds``).

    Equation (5): every round before the current one. ``weighting="authors"``: the authors'
    loop tags the rows of its first round 0 and those of its round j >= 2 with j, and penalises
    tags below the round index it last set, so from round 2 on (0-based) the round just finished
    is left at 0 with the current one: rounds 0 and 1..k-2 at round k.
    """
    rounds = np.asarray(rounds)
    if weighting == "authors":
        return ((rounds == 0) & (current_round >= 1)) | ((rounds >= 1) & (rounds <= current_round - 2))
    return (rounds >= 0) & (rounds < current_round)


def adril_rewards(
    rounds: np.ndarray,
    current_round: int,
    *,
    n_expert: int | None = None,
    n_past: int | None = None,
    weighting: str = "count",
    scale: float = 1.0,
) -> np.ndarray:
    """AdRIL's reward (minus the cost of equation 5, indicator kernel) of each row, from its round.

    rounds: (N,) int, ``EXPERT_ROUND`` (-1) for expert rows, the learner round 0, 1, ... otherwise.
    current_round: k; rows of round k (or later) are the current round's and get 0 (under
    ``weighting="authors"`` the round before too, see ``penalised``).
    n_expert, n_past: |D_E| and |D̄_k|; counted in ``rounds`` when not given (pass them when the
    rows are split across arrays, as in ``moma.algorithms.replay.ImitationReplayBuffer``).
    ``weighting="authors"`` needs both: the expert's trajectories and the learner's completed
    episodes of the rounds before k.
    scale: a positive factor on every reward (it does not change the optimal policy; the learners
    use |D_E| so that expert rows get 1, as in SQIL).
    Returns (N,) float32.
    """
    rounds = np.asarray(rounds)
    expert = rounds == EXPERT_ROUND
    past = penalised(rounds, current_round, weighting)
    if weighting == "authors" and (n_expert is None or n_past is None):
        raise ValueError("weighting='authors' counts trajectories: pass n_expert (expert trajectories) and n_past (learner episodes)")
    if n_expert is None:
        n_expert = int(expert.sum())
    if n_past is None:
        n_past = int(past.sum())
    w_e, w_l = adril_weights(n_expert, n_past, current_round, weighting)
    return (scale * (w_e * expert - w_l * past)).astype(np.float32)


def sqil_rewards(rounds: np.ndarray) -> np.ndarray:
    """SQIL's labels: 1 for expert rows (round ``EXPERT_ROUND``), 0 for the learner's. (N,) float32."""
    return (np.asarray(rounds) == EXPERT_ROUND).astype(np.float32)


def gaussian_kernel_rewards(
    x: torch.Tensor,
    expert: torch.Tensor,
    learner: torch.Tensor,
    bandwidth: float,
    scale: float = 1.0,
    chunk: int = 8192,
) -> torch.Tensor:
    """Equation (5) with a Gaussian kernel: ``mean_E K(x, e) - mean_L K(x, l)`` for each row of x.

    x: (N, d) the rows to reward; expert: (M_E, d) expert rows; learner: (M_L, d) rows of earlier
    rounds (may be empty: no penalty yet). Means over (sub)samples are unbiased estimates of the
    kernel mean embeddings 1/|D| Σ K(·, y). K(x, y) = exp(-|x - y|^2 / (2 h^2)), h = bandwidth,
    on whatever features the caller passes (moma uses expert-normalised (s, a)). Returns (N,).
    """
    if bandwidth <= 0:
        raise ValueError(f"bandwidth must be positive, got {bandwidth}")
    out = torch.empty(len(x), dtype=x.dtype, device=x.device)
    gamma = 1.0 / (2.0 * bandwidth**2)
    for start in range(0, len(x), chunk):  # chunks of rows bound the memory of the distance matrix
        xb = x[start : start + chunk]
        r = torch.exp(-gamma * torch.cdist(xb, expert).pow(2)).mean(1)
        if len(learner):
            r = r - torch.exp(-gamma * torch.cdist(xb, learner).pow(2)).mean(1)
        out[start : start + chunk] = scale * r
    return out


def gail_discriminator_loss(expert_logits: torch.Tensor, learner_logits: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """GAIL's discriminator loss: logistic regression, expert rows labelled 1, learner rows 0.

    D = sigmoid(logit) is the probability that (s, a) is the expert's. The discriminator maximises
    ``expert_term + learner_term`` with expert_term = E_E[log D] and learner_term = E_pi[log(1 - D)],
    so ``f_loss = -(expert_term + learner_term)`` (binary cross-entropy summed over both halves).
    """
    expert_term = F.logsigmoid(expert_logits).mean()  # log D on expert rows
    learner_term = F.logsigmoid(-learner_logits).mean()  # log(1 - D) on learner rows
    f_loss = -(expert_term + learner_term)
    with torch.no_grad():
        metrics = {
            "disc_loss": float(f_loss),
            "disc_expert_acc": float((expert_logits > 0).float().mean()),
            "disc_learner_acc": float((learner_logits < 0).float().mean()),
            "disc_expert_d": float(torch.sigmoid(expert_logits).mean()),
            "disc_learner_d": float(torch.sigmoid(learner_logits).mean()),
        }
    return f_loss, metrics


def gail_reward(logits: torch.Tensor) -> torch.Tensor:
    """The generator's reward ``-log(1 - D)`` = softplus(logit): >= 0, larger where D says expert."""
    return F.softplus(logits)
