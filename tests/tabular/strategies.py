"""Shared hypothesis strategies and settings for the tabular suite (small, so it stays fast)."""

import numpy as np
from hypothesis import settings, strategies as st

from moma.tabular.mdp import random_mdp, random_policy

# Applied per test (not a global profile, which would change other suites' settings).
FAST = settings(max_examples=15, deadline=None)


@st.composite
def mdp_and_policies(draw, max_S=4, max_A=3, max_T=6, min_S=1):
    """(mdp, pi, pi_E): S in min_S..max_S, A in 2..max_A, T in 1..max_T, Dirichlet rows."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    S = draw(st.integers(min_S, max_S))
    A = draw(st.integers(2, max_A))
    T = draw(st.integers(1, max_T))
    conc = draw(st.sampled_from([0.2, 1.0]))  # 0.2: nearly deterministic rows
    mdp = random_mdp(S, A, T, rng, concentration=conc)
    return mdp, random_policy(mdp, rng, conc), random_policy(mdp, rng, conc)
