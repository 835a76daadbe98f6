"""Pure torch functions: payoffs, player losses, penalties, reward maps. No loops, no envs.

Convention (STYLE.md): write the payoff ``gap = learner_term - expert_term`` once, then
``f_loss = -gap + penalty`` (f maximises) and ``pi_loss = gap + regulariser`` (pi minimises).
"""

from moma.game.penalties import gradient_penalty, interpolate, orthogonal_regularizer

__all__ = ["gradient_penalty", "interpolate", "orthogonal_regularizer"]
