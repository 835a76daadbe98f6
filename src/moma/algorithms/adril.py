"""AdRIL: Adversarial Reward-moment Imitation Learning (supplementary B.2, equation 5, Table 10).

AdRIL is SAC (soft Q-learning DQN for discrete actions) whose replay buffer holds every expert
transition from the start and relabels the whole buffer at the end of each round of
``f_update_every`` environment steps with minus the cost of equation (5): under the indicator
kernel, expert rows +1/|D_E|, the rows of every earlier round -1/|D̄_k| (all learner data so far),
the current round's rows 0 (times ``reward_scale``, |D_E| by default, so that expert rows get 1).
The round of each row is a field of the buffer of its own (``ImitationReplayBuffer.rounds``);
the rewards are this file's labelers (``IndicatorLabels``, ``GaussianKernelLabels``), the maths
pure functions of ``moma.game.online``. Sampling is standard by default (HalfCheetah) or balanced
(an expert row with probability 1/2, Figure 7's option for Ant).

The authors' loop calls SB3's ``learn(1250)`` once per round, so each of their rounds restarts the
linear learning rate at 7.3e-4, resets the environment and begins with SB3's 100 random-action
steps without updates. ``restart_every=1250``, the default, does the same inside one ``learn()`` call
(``moma.algorithms.sb3_glue.RestartCallback``); ``restart_every=None`` decays the learning rate once
over the whole run instead (the two loops' curves are on the documentation's results page).

    moma train adril --env HalfCheetahBulletEnv-v0 \\
        --demos ../shared/data/paper-experts/HalfCheetahBulletEnv-v0/demos.npz --trusted --n-trajectories 5
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

from moma.algorithms.online import OffPolicyConfig, OffPolicyLearner, check_offpolicy_config
from moma.config import field
from moma.errors import ConfigError
from moma.game.online import EXPERT_ROUND, WEIGHTINGS, adril_rewards, gaussian_kernel_rewards

if TYPE_CHECKING:  # pragma: no cover
    from moma.algorithms.replay import ImitationReplayBuffer

NAME = "adril"
KERNELS = ("indicator", "gaussian")


@dataclasses.dataclass(frozen=True)
class Config(OffPolicyConfig):
    """AdRIL's settings: Table 10 (SAC's are those of ``OffPolicyConfig``)."""

    sampling: str = field("standard", "C.3: standard sampling (HalfCheetah); \"balanced\" for Ant (Figure 7)")
    f_update_every: int = field(1250, "Table 10: environment steps per round (reward recomputation)")
    restart_every: int | None = field(1250, "the authors' Bullet loop: SB3's learn(1250) once per round (their other envs: every 25,000); keep it equal to f_update_every; none: one decay over the run")
    weighting: str = field("count", "\"count\": equation (5); \"authors\": the authors' code (expert 1/N_E trajectories, past -1/episodes so far, the round just finished at 0); \"rounds\": expert 1, past -1/k (times reward_scale)", choices=WEIGHTINGS)
    reward_scale: float | None = field(None, "factor on the rewards; None: |D_E| (expert rows get 1), or 1 under weighting=\"authors\"")
    kernel: str = field("indicator", "\"indicator\" (equation 5 as run in the paper) or \"gaussian\" (B.2)", choices=KERNELS)
    bandwidth: float = field(1.0, "Gaussian kernel width on expert-normalised (s, a)")
    n_centres: int = field(1024, "Gaussian kernel: sampled rows per side for the kernel means")

    def __post_init__(self):
        check_config(self)


def check_config(cfg: Config) -> None:
    check_offpolicy_config(cfg)
    if cfg.f_update_every < 1:
        raise ConfigError(f"f_update_every must be at least 1, got {cfg.f_update_every}")


# -- the rewards: equation (5) over the buffer, one labeler per kernel --------------------------------


class IndicatorLabels:
    """Equation (5) under the indicator kernel, from each row's round (``adril_rewards``): expert
    rows +w_E, rows of earlier rounds -w_L, the current round's 0, times ``reward_scale`` (None:
    |D_E|, so that expert rows get 1 as in SQIL; 1 under ``weighting="authors"``, the authors'
    numbers, expert rows 1/N_E). Relabelled at the end of every round.

    weighting (``adril_weights``): "count" counts rows (equation 5); "authors" counts what the
    authors' code counts, the expert's trajectories and the learner's episodes completed in the
    earlier rounds (so each round must complete one: their code divides by zero otherwise);
    "rounds": expert 1, past 1/k.
    """

    def __init__(self, weighting: str = "count", reward_scale: float | None = None):
        if weighting not in WEIGHTINGS:
            raise ConfigError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
        self.weighting, self.reward_scale = weighting, reward_scale
        self.scale = 1.0  # set from the expert rows by setup()

    def setup(self, buffer: "ImitationReplayBuffer") -> None:
        if self.weighting == "authors" and not buffer.expert.n_trajectories:
            raise ConfigError("weighting='authors' needs the expert's number of trajectories (ExpertRows.n_trajectories)")
        default = 1.0 if self.weighting == "authors" else len(buffer.expert)
        self.scale = float(default if self.reward_scale is None else self.reward_scale)

    def relabel(self, buffer: "ImitationReplayBuffer") -> tuple[np.ndarray, np.ndarray]:
        n, k = buffer.size(), buffer.current_round
        rounds = buffer.rounds[:n]
        earlier = (rounds >= 0) & (rounds < k)
        if self.weighting == "authors":  # trajectories, and the learner's episodes completed so far
            n_expert, n_past = int(buffer.expert.n_trajectories), int((buffer.dones[:n] * earlier).sum())
            if k >= 1 and n_past == 0:  # the authors' code divides by zero here
                raise ConfigError(
                    f"AdRIL weighting='authors' divides by the learner's completed episodes, and none ended "
                    f"in the {k} round(s) of {buffer.round_length} steps so far (rounds shorter "
                    f"than an episode?): use weighting='count', or a longer f_update_every")
        else:
            n_expert, n_past = len(buffer.expert), int(earlier.sum())
        kw = dict(n_expert=n_expert, n_past=n_past, weighting=self.weighting, scale=self.scale)
        expert_rounds = np.full(len(buffer.expert), EXPERT_ROUND, dtype=np.int32)
        return adril_rewards(expert_rounds, k, **kw), adril_rewards(rounds, k, **kw).reshape(rounds.shape)

    def label(self, buffer: "ImitationReplayBuffer", obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        return np.zeros(buffer.n_envs, dtype=np.float32)  # the current round's rows: 0

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class GaussianKernelLabels:
    """B.2's Gaussian kernel in place of the indicator (``gaussian_kernel_rewards``): the reward of
    a row x is mean_E K(x, e) - mean_L K(x, l) over ``n_centres`` rows of D_E and of the earlier
    rounds, drawn anew at every relabel from the buffer's generator; K has width ``bandwidth`` on
    (s, a), the observations normalised by the expert's (one-hot actions when discrete). A row
    added during a round is rewarded at once, against the last relabel's centres. (The kernel's
    rewards are not scaled: ``reward_scale`` is the indicator's.)"""

    def __init__(self, bandwidth: float = 1.0, n_centres: int = 1024):
        self.bandwidth, self.n_centres = float(bandwidth), int(n_centres)
        self._centres: tuple[torch.Tensor, torch.Tensor] | None = None

    def setup(self, buffer: "ImitationReplayBuffer") -> None:
        obs = np.asarray(buffer.expert.obs, dtype=np.float32).reshape(len(buffer.expert), -1)
        self._obs_mean, self._obs_std = obs.mean(0), obs.std(0) + 1e-6
        self._expert_feats = self.features(buffer, buffer.expert.obs, buffer.expert.acts)

    def features(self, buffer: "ImitationReplayBuffer", obs: np.ndarray, acts: np.ndarray) -> torch.Tensor:
        """Expert-normalised (s, a), (N, d)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(len(obs), int(np.prod(buffer.obs_shape)))
        obs = (obs - self._obs_mean) / self._obs_std
        if isinstance(buffer.action_space, gym.spaces.Discrete):
            acts = np.eye(buffer.action_space.n, dtype=np.float32)[np.asarray(acts).reshape(-1).astype(np.int64)]
        acts = np.asarray(acts, dtype=np.float32).reshape(len(obs), -1 if len(obs) else buffer.action_dim)
        return torch.as_tensor(np.concatenate([obs, acts], 1))

    def relabel(self, buffer: "ImitationReplayBuffer") -> tuple[np.ndarray, np.ndarray]:
        n, k, rng = buffer.size(), buffer.current_round, buffer.rng
        rounds = buffer.rounds[:n]
        e_idx = rng.choice(len(buffer.expert), size=min(self.n_centres, len(buffer.expert)), replace=False)
        past = np.flatnonzero((rounds >= 0) & (rounds < k))
        l_idx = rng.choice(past, size=min(self.n_centres, len(past)), replace=False) if len(past) else past
        rows, envs = np.divmod(l_idx, buffer.n_envs)
        self._centres = (self._expert_feats[e_idx], self.features(buffer, buffer.observations[rows, envs], buffer.actions[rows, envs]))
        learner = np.zeros((n, buffer.n_envs), dtype=np.float32)
        if n:
            m = n * buffer.n_envs
            feats = self.features(buffer, buffer.observations[:n].reshape(m, *buffer.obs_shape), buffer.actions[:n].reshape(m, -1))
            learner = self._rewards(feats).numpy().reshape(n, buffer.n_envs)
        return self._rewards(self._expert_feats).numpy(), learner

    def label(self, buffer: "ImitationReplayBuffer", obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs).reshape(buffer.n_envs, *buffer.obs_shape)
        return self._rewards(self.features(buffer, obs, np.asarray(action).reshape(buffer.n_envs, -1))).numpy()

    def _rewards(self, feats: torch.Tensor) -> torch.Tensor:
        expert_c, learner_c = self._centres
        return gaussian_kernel_rewards(feats, expert_c, learner_c, self.bandwidth, scale=1.0)

    def state_dict(self) -> dict[str, Any]:
        return {} if self._centres is None else {"centres": self._centres}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._centres = state.get("centres", self._centres)


def labels_for(cfg: Config):
    """AdRIL's labeler for ``cfg``: the indicator kernel (equation 5 as the paper runs it) or B.2's
    Gaussian kernel."""
    if cfg.kernel == "gaussian":
        return GaussianKernelLabels(cfg.bandwidth, cfg.n_centres)
    return IndicatorLabels(cfg.weighting, cfg.reward_scale)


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

    def labeler(self):
        return labels_for(self.config)

    def round_length(self) -> int:
        return self.config.f_update_every
