"""SQIL: Soft Q Imitation Learning (Reddy et al. 2019; Table 9).

SAC (soft Q-learning DQN for discrete actions) whose replay buffer holds the expert transitions,
labelled 1, beside the learner's, labelled 0, with balanced sampling: half of every batch from the
expert rows. Only the buffer changes (``ImitationReplayBuffer(labels="sqil")``); SB3 trains.

    moma train sqil --env HalfCheetahBulletEnv-v0 \\
        --demos ../shared/data/paper-experts/HalfCheetahBulletEnv-v0/demos.npz --trusted --n-trajs 5
"""

from __future__ import annotations

import dataclasses

from moma.config import field
from moma.algorithms.online import OffPolicyConfig, OffPolicyLearner

NAME = "sqil"


@dataclasses.dataclass(frozen=True)
class Config(OffPolicyConfig):
    """SQIL's settings: Table 9 (in ``OffPolicyConfig``) with balanced sampling (Reddy et al.)."""

    sampling: str = field("balanced", "Reddy et al.: half expert, half learner rows in every batch")


def buffer_kwargs(cfg: Config, expert) -> dict:
    return dict(expert=expert, labels="sqil", sampling=cfg.sampling, expert_fraction=cfg.expert_fraction)


class SQIL(OffPolicyLearner):
    """SQIL as a moma learner: ``SQIL(env, demos=..., config=SQIL.Config(...), seed=0).learn(n)``."""

    name = NAME
    Config = Config

    buffer_kwargs = staticmethod(buffer_kwargs)
