"""AdRIL: Adversarial Reward-moment Imitation Learning (supplementary B.2, equation 5, Table 10).

AdRIL is SAC (soft Q-learning DQN for discrete actions) whose replay buffer holds every expert
transition from the start and relabels the whole buffer at the end of each round of
``f_update_freq`` environment steps with minus the cost of equation (5): under the indicator
kernel, expert rows +1/|D_E|, the rows of every earlier round -1/|D̄_k| (all learner data so far),
the current round's rows 0 (times ``reward_scale``, |D_E| by default, so that expert rows get 1).
The round of each row is a field of the buffer of its own (``ImitationReplayBuffer.rounds``).
Sampling is standard by default (HalfCheetah) or balanced (an expert row with probability 1/2,
Figure 7's option for Ant).

The authors' loop calls SB3's ``learn(1250)`` once per round, so each of their rounds restarts the
linear learning rate at 7.3e-4, resets the environment and begins with SB3's 100 random-action
steps without updates. ``restart_every=1250``, the default, does the same inside one ``learn()`` call
(``moma.algorithms.online.RestartCallback``); ``restart_every=None`` decays the learning rate once
over the whole run instead (the two loops' curves are on the documentation's results page).

    moma train adril --env HalfCheetahBulletEnv-v0 \\
        --demos ../shared/data/paper-experts/HalfCheetahBulletEnv-v0/demos.npz --trusted --n-trajs 5
"""

from __future__ import annotations

import dataclasses

from moma.algorithms.online import OffPolicyConfig, OffPolicyLearner, check_offpolicy_config
from moma.config import field
from moma.errors import ConfigError
from moma.game.online import WEIGHTINGS

NAME = "adril"


@dataclasses.dataclass(frozen=True)
class Config(OffPolicyConfig):
    """AdRIL's settings: Table 10 (SAC's are those of ``OffPolicyConfig``)."""

    sampling: str = field("standard", "C.3: standard sampling (HalfCheetah); \"balanced\" for Ant (Figure 7)")
    f_update_freq: int = field(1250, "Table 10: environment steps per round (reward recomputation)")
    restart_every: int | None = field(1250, "the authors' Bullet loop: SB3's learn(1250) once per round (their other envs: every 25,000); keep it equal to f_update_freq; none: one decay over the run")
    weighting: str = field("count", "\"count\": equation (5); \"authors\": the authors' code (expert 1/N_E trajectories, past -1/episodes so far, the round just finished at 0); \"rounds\": expert 1, past -1/k (times reward_scale)", choices=WEIGHTINGS)
    reward_scale: float | None = field(None, "factor on the rewards; None: |D_E| (expert rows get 1), or 1 under weighting=\"authors\"")
    kernel: str = field("indicator", "\"indicator\" (equation 5 as run in the paper) or \"gaussian\" (B.2)", choices=("indicator", "gaussian"))
    bandwidth: float = field(1.0, "Gaussian kernel width on expert-normalised (s, a)")
    n_centres: int = field(1024, "Gaussian kernel: sampled rows per side for the kernel means")

    def __post_init__(self):
        check_config(self)


def check_config(cfg: Config) -> None:
    check_offpolicy_config(cfg)
    if cfg.f_update_freq < 1:
        raise ConfigError(f"f_update_freq must be at least 1, got {cfg.f_update_freq}")


def buffer_kwargs(cfg: Config, expert) -> dict:
    return dict(
        expert=expert, labels="adril", sampling=cfg.sampling, expert_fraction=cfg.expert_fraction,
        round_length=cfg.f_update_freq, weighting=cfg.weighting, reward_scale=cfg.reward_scale,
        kernel=cfg.kernel, bandwidth=cfg.bandwidth, n_centres=cfg.n_centres,
    )


#: Environment presets (``AdRIL.config_for(env)``, ``moma train``, ``moma reproduce``):
#: - on the paper's Bullet tasks the rewards are those of the authors' released buffer
#:   (``weighting="authors"``), which produced the paper's curves: on HalfCheetah with 5
#:   trajectories it reached the expert at 150k on seeds 0 to 4 (2152.3, 2173.4, 2147.4,
#:   2161.6, 2134.5; mean 2153.8 +- 6.6, the paper 2176 +- 7),
#:   where equation (5)'s weighting (``"count"``, the default elsewhere) missed on seed 1
#:   (-1488.6; the documentation's results page has the runs and the diagnosis);
#: - C.3 samples an expert trajectory with probability 1/2 on Ant, uniformly over the buffer on
#:   HalfCheetah.
PRESETS = {
    "HalfCheetahBulletEnv-v0": {"weighting": "authors"},
    "AntBulletEnv-v0": {"weighting": "authors", "sampling": "balanced"},
}


class AdRIL(OffPolicyLearner):
    """AdRIL as a moma learner: ``AdRIL(env, demos=..., config=AdRIL.Config(...), seed=0).learn(n)``."""

    name = NAME
    Config = Config
    presets = PRESETS

    buffer_kwargs = staticmethod(buffer_kwargs)
