"""Explicit randomness: one seed gives the same numbers everywhere (numpy, torch, the envs)."""

from __future__ import annotations

import random

import numpy as np
import torch


def seed_everything(seed: int) -> np.random.Generator:
    """Seed Python, numpy's legacy global state and torch; return a fresh numpy Generator."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def torch_generator(seed: int) -> torch.Generator:
    gen = torch.Generator()
    gen.manual_seed(seed)
    return gen


# -- the named streams of one run's seed ---------------------------------------------------------
# Every seed a learner derives from its run's seed is written here, so that the streams stay
# independent and a reader sees them all at once. They are fixed formulas (not SeedSequence) so
# that every number moma has published stays reproducible.

#: Environment seeds of interactive rounds' rollouts: far from the evaluation seeds (1e6 + k) and
#: from the demonstration seeds (0, 1, ...), so a learner is never scored on the episodes it trained on.
ROLLOUT_SEED_STRIDE = 10_000_000


def rollout_seed(seed: int, round_index: int) -> int:
    """First episode seed of round ``round_index``'s rollouts (interactive learners)."""
    return ROLLOUT_SEED_STRIDE * (int(seed) + 1) + 10_000 * int(round_index)


def minibatch_seed(seed: int, offset: int = 7919) -> int:
    """The offline learners' minibatch and noise generator (apart from the weights' ``seed``)."""
    return int(seed) * 1_000_003 + offset


def boundary_seed(seed: int, index: int) -> int:
    """Seed of an online learner's training envs' reset at checkpoint ``index``."""
    return int(seed) * 1_000_003 + 7919 * int(index)


def restart_seed(seed: int, index: int) -> int:
    """Seed of the training envs' reset at restart ``index`` (distinct from ``boundary_seed``'s)."""
    return int(seed) * 1_000_003 + 104_729 * int(index) + 1
