"""SQIL: Soft Q Imitation Learning (Reddy et al. 2019; Table 9).

SAC (soft Q-learning DQN for discrete actions) whose replay buffer holds the expert transitions,
labelled 1, beside the learner's, labelled 0 (``SQILLabels``), with balanced sampling: half of
every batch from the expert rows. Only the buffer's rewards change; SB3 trains.

    moma train sqil --env HalfCheetahBulletEnv-v0 \\
        --demos ../shared/data/paper-experts/HalfCheetahBulletEnv-v0/demos.npz --trusted --n-trajectories 5
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from moma.algorithms.online import OffPolicyConfig, OffPolicyLearner
from moma.config import field
from moma.game.online import EXPERT_ROUND, sqil_rewards

if TYPE_CHECKING:  # pragma: no cover
    from moma.algorithms.replay import ImitationReplayBuffer

NAME = "sqil"


@dataclasses.dataclass(frozen=True)
class Config(OffPolicyConfig):
    """SQIL's settings: Table 9 (in ``OffPolicyConfig``) with balanced sampling (Reddy et al.)."""

    sampling: str = field("balanced", "Reddy et al.: half expert, half learner rows in every batch")


class SQILLabels:
    """SQIL's rewards (``moma.game.online.sqil_rewards``): expert rows 1, learner rows 0, for the
    whole run (a ``moma.algorithms.replay.Labeler``)."""

    def setup(self, buffer: "ImitationReplayBuffer") -> None:
        pass

    def relabel(self, buffer: "ImitationReplayBuffer") -> tuple[np.ndarray, np.ndarray]:
        expert_rounds = np.full(len(buffer.expert), EXPERT_ROUND, dtype=np.int32)
        return sqil_rewards(expert_rounds), sqil_rewards(buffer.rounds[: buffer.size()])

    def label(self, buffer: "ImitationReplayBuffer", obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        return np.zeros(buffer.n_envs, dtype=np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class SQIL(OffPolicyLearner):
    """SQIL as a moma learner: ``SQIL(env, demos=..., config=SQIL.Config(...), seed=0).learn(n)``."""

    name = NAME
    Config = Config

    def labeler(self) -> SQILLabels:
        return SQILLabels()
