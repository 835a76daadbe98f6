"""moma.tabular: the exact tabular toolkit (numpy float64, scipy HiGHS for LPs).

- ``mdp``: ``TabularMDP`` (validated P[s, a, s'], r[s, a], init, T), occupancies, Q / V / J,
  optimal and soft (max-entropy) value iteration, the causal entropy H(pi) of Lemma 8.
- ``payoffs``: U_1, U_2, U_3 as moment vectors; the ``MomentClass`` protocol and its box and
  linear kinds (its docstring says how to add one); exact best responses and sup_f U_j;
  recoverability H.
- ``solvers``: Theorem 1's primal (``solve_primal``) and dual (``solve_dual``) game solvers;
  both warn (``NotReachedWarning``) when they stop short of their target.
- ``constructions``: UNICYCLE (Lemma 7), the one-state, trap and H-recoverable MDPs.
- ``bounds``: worst gaps by LP / search, ``run_bounds`` (Table 1's slopes), Lemma 8's check,
  ``demo_section`` for ``moma demo``.
- ``appendix_e``: E.1 (Lemmas 9, 10) and E.2 (equations 6, 7, the PSDP-style procedure).
- ``gym_env.TabularEnv`` and ``expert.TabularExpert``: any tabular MDP for the deep algorithms.
- ``cli``: ``moma bounds``.
"""

from moma.tabular.constructions import (
    Construction,
    off_q_trap,
    recoverable_mdp,
    reward_gap_mdp,
    unicycle,
    unicycle_gap,
    unicycle_learner,
)
from moma.tabular.mdp import (
    TabularMDP,
    as_policy,
    occupancy,
    optimal_policy,
    policy_entropy,
    q_values,
    random_mdp,
    random_policy,
    soft_value_iteration,
    state_occupancy,
    value,
)
from moma.tabular.payoffs import (
    BoxClass,
    LinearClass,
    MomentClass,
    best_response,
    box_class,
    default_class,
    imitation_gap,
    linear_class,
    moment_vector,
    payoff,
    recoverability,
    sup_payoff,
)
from moma.tabular.solvers import (
    NotReachedWarning,
    SolverResult,
    solve_dual,
    solve_primal,
    theorem1_parameters,
)

__all__ = [
    "BoxClass", "Construction", "LinearClass", "MomentClass", "NotReachedWarning", "SolverResult",
    "TabularMDP", "as_policy", "best_response", "box_class", "default_class", "imitation_gap",
    "linear_class", "moment_vector", "occupancy", "off_q_trap", "optimal_policy", "payoff",
    "policy_entropy", "q_values", "random_mdp", "random_policy", "recoverability",
    "recoverable_mdp", "reward_gap_mdp", "soft_value_iteration", "solve_dual", "solve_primal",
    "state_occupancy", "sup_payoff", "theorem1_parameters", "unicycle", "unicycle_gap",
    "unicycle_learner", "value",
]
