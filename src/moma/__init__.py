"""moma: MOment MAtching, game-theoretic imitation learning.

The algorithms of "Of Moments and Matching" (Swamy et al., ICML 2021), their baselines, and an
exact tabular toolkit for the paper's theory.
"""

__version__ = "0.1.0"
