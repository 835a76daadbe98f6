"""The imitation replay buffer: SB3's ``ReplayBuffer`` for the learner's rows, the expert's rows
kept apart, a round field of its own, and imitation labels as the rewards SB3 samples.

- ``ExpertRows`` / ``expert_rows``: a ``Dataset``'s transitions as a replay buffer stores them.
- ``ImitationReplayBuffer``: the expert rows are never overwritten when the circular buffer wraps;
  ``rounds`` gives the round that produced each learner row (``EXPERT_ROUND`` for expert rows);
  the rewards are SQIL's (expert 1, learner 0) or AdRIL's equation (5), recomputed for the whole
  buffer, vectorised, at the end of every round of ``round_length`` environment steps. Sampling is
  "standard" (uniform over expert and learner rows) or "balanced" (a fixed fraction of each batch
  from the expert rows), from the buffer's own seeded generator (checkpointed with it).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from moma.errors import ConfigError, DataError
from moma.game.online import EXPERT_ROUND, adril_rewards, gaussian_kernel_rewards, sqil_rewards

SAMPLINGS = ("standard", "balanced")
LABELS = ("sqil", "adril")
KERNELS = ("indicator", "gaussian")

# -- expert data ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ExpertRows:
    """Expert transitions in the form a replay buffer stores them.

    obs, next_obs (N, *obs_shape) float32; acts (N, act_dim) float32 in SB3's buffer space (Box
    actions rescaled to [-1, 1], as SAC stores them) or (N, 1) int64 for Discrete; dones (N,)
    float32: 1 where s' is terminal (early termination; truncation is not termination);
    n_trajectories: the demonstrations' trajectories (AdRIL's ``weighting="authors"`` counts them).
    """

    obs: np.ndarray
    acts: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray
    n_trajectories: int | None = None

    def __len__(self) -> int:
        return len(self.obs)


def expert_rows(dataset, action_space: gym.Space) -> ExpertRows:
    """The transitions of ``dataset`` (a ``moma.data.Dataset``) for ``ImitationReplayBuffer``.

    Steps without a recorded s' (the last step of each of the paper's trajectories) are left out.
    """
    from moma.data import ActionScaler

    tr = dataset.transitions()
    if isinstance(action_space, gym.spaces.Box):
        acts = ActionScaler.from_space(action_space).to_unit(tr.acts.reshape(len(tr), -1)).astype(np.float32)
    else:
        acts = tr.acts.reshape(len(tr), 1).astype(np.int64)
    return ExpertRows(
        obs=tr.obs.astype(np.float32),
        acts=acts,
        next_obs=tr.next_obs.astype(np.float32),
        dones=tr.terminated.astype(np.float32),
        n_trajectories=len(dataset),
    )


# -- the replay buffer ----------------------------------------------------------------------------


class ImitationReplayBuffer(ReplayBuffer):
    """SB3 ``ReplayBuffer`` with expert rows, a round field and imitation labels as rewards.

    Pass it as ``replay_buffer_class`` with ``replay_buffer_kwargs=dict(expert=ExpertRows, ...)``.

    expert: the expert rows (kept in arrays of their own, never overwritten).
    labels: "sqil" (expert 1, learner 0) or "adril" (equation 5, see ``moma.game.online``).
    sampling: "standard" (uniform over expert and learner rows) or "balanced" (exactly
        ``round(expert_fraction * batch_size)`` expert rows per batch, the rest learner rows).
    round_length: environment steps per round (AdRIL's f_update_freq); None: a single round.
    weighting: AdRIL's "count" (equation 5), "authors" (the authors' code: trajectories and
        completed episodes for rows, the round just finished unpenalised) or "rounds", see
        ``moma.game.online.adril_weights``.
    reward_scale: factor on AdRIL's rewards; None: |D_E|, so that expert rows get 1 as in SQIL
        (1 under ``weighting="authors"``: the authors' numbers, expert rows 1/N_E).
    kernel: "indicator" (equation 5 as the paper runs it) or "gaussian" (B.2's relaxation) with
        ``bandwidth`` on expert-normalised (s, a) features and ``n_centres`` sampled rows per side.
    seed: the buffer's sampling generator.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: gym.Space,
        action_space: gym.Space,
        device: torch.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        *,
        expert: ExpertRows,
        labels: str = "sqil",
        sampling: str = "balanced",
        expert_fraction: float = 0.5,
        round_length: int | None = None,
        weighting: str = "count",
        reward_scale: float | None = None,
        kernel: str = "indicator",
        bandwidth: float = 1.0,
        n_centres: int = 1024,
        seed: int = 0,
    ):
        if optimize_memory_usage:
            raise ConfigError("ImitationReplayBuffer does not support optimize_memory_usage")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        if labels not in LABELS:
            raise ConfigError(f"labels must be one of {LABELS}, got {labels!r}")
        if sampling not in SAMPLINGS:
            raise ConfigError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
        if kernel not in KERNELS:
            raise ConfigError(f"kernel must be one of {KERNELS}, got {kernel!r}")
        if round_length is not None and round_length < 1:
            raise ConfigError(f"round_length (f_update_freq) must be at least 1, got {round_length}")
        if len(expert) == 0:
            raise DataError("ImitationReplayBuffer: no expert transitions")
        self.expert = ExpertRows(
            obs=np.asarray(expert.obs, dtype=np.float32).reshape(len(expert), *self.obs_shape),
            acts=np.asarray(expert.acts).reshape(len(expert), self.action_dim).astype(self.actions.dtype),
            next_obs=np.asarray(expert.next_obs, dtype=np.float32).reshape(len(expert), *self.obs_shape),
            dones=np.asarray(expert.dones, dtype=np.float32).reshape(len(expert)),
            n_trajectories=expert.n_trajectories,
        )
        if weighting == "authors" and labels == "adril" and not expert.n_trajectories:
            raise ConfigError("weighting='authors' needs the expert's number of trajectories (ExpertRows.n_trajectories)")
        self.labels, self.sampling, self.expert_fraction = labels, sampling, float(expert_fraction)
        self.round_length, self.weighting, self.kernel = round_length, weighting, kernel
        default_scale = 1.0 if weighting == "authors" else len(expert)
        self.reward_scale = float(default_scale if reward_scale is None else reward_scale)
        self.bandwidth, self.n_centres = float(bandwidth), int(n_centres)
        # The round that produced each learner row: a field of its own (STYLE.md, 4).
        self.rounds = np.full((self.buffer_size, self.n_envs), EXPERT_ROUND - 1, dtype=np.int32)
        self.expert_rewards = np.zeros(len(expert), dtype=np.float32)
        self.current_round = 0
        self.n_steps_added = 0  # environment steps (calls of add) so far
        self.rng = np.random.default_rng(seed)
        self._centres: tuple[torch.Tensor, torch.Tensor] | None = None
        if kernel == "gaussian":
            feats = self._features(self.expert.obs, self.expert.acts, fit=True)
            self._expert_feats = feats
        self.relabel()

    # labels -------------------------------------------------------------------------------------

    @property
    def n_learner(self) -> int:
        """Learner rows stored (each env copy's row counts)."""
        return (self.buffer_size if self.full else self.pos) * self.n_envs

    def _features(self, obs: np.ndarray, acts: np.ndarray, fit: bool = False) -> torch.Tensor:
        """Expert-normalised (s, a) for the Gaussian kernel (one-hot actions when discrete)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(len(obs), int(np.prod(self.obs_shape)))
        if fit:
            self._obs_mean, self._obs_std = obs.mean(0), obs.std(0) + 1e-6
        obs = (obs - self._obs_mean) / self._obs_std
        if isinstance(self.action_space, gym.spaces.Discrete):
            acts = np.eye(self.action_space.n, dtype=np.float32)[np.asarray(acts).reshape(-1).astype(np.int64)]
        acts = np.asarray(acts, dtype=np.float32).reshape(len(obs), -1 if len(obs) else self.action_dim)
        return torch.as_tensor(np.concatenate([obs, acts], 1))

    def relabel(self) -> None:
        """Recompute the reward of every stored row (expert and learner), vectorised."""
        n = self.buffer_size if self.full else self.pos
        rounds = self.rounds[:n]
        expert_rounds = np.full(len(self.expert), EXPERT_ROUND, dtype=np.int32)
        if self.labels == "sqil":
            self.rewards[:n] = sqil_rewards(rounds)
            self.expert_rewards[:] = sqil_rewards(expert_rounds)
            return
        if self.kernel == "indicator":
            earlier = (rounds >= 0) & (rounds < self.current_round)
            if self.weighting == "authors":  # trajectories, and the learner's episodes completed so far
                n_expert, n_past = int(self.expert.n_trajectories), int((self.dones[:n] * earlier).sum())
                if self.current_round >= 1 and n_past == 0:  # the authors' code divides by zero here
                    raise ConfigError(
                        f"AdRIL weighting='authors' divides by the learner's completed episodes, and none ended "
                        f"in the {self.current_round} round(s) of {self.round_length} steps so far (rounds shorter "
                        f"than an episode?): use weighting='count', or a longer f_update_freq")
            else:
                n_expert, n_past = len(self.expert), int(earlier.sum())
            kw = dict(n_expert=n_expert, n_past=n_past, weighting=self.weighting, scale=self.reward_scale)
            self.rewards[:n] = adril_rewards(rounds, self.current_round, **kw).reshape(rounds.shape)
            self.expert_rewards[:] = adril_rewards(expert_rounds, self.current_round, **kw)
            return
        # Gaussian kernel: kernel means over sampled centres of D_E and of the earlier rounds.
        e_idx = self.rng.choice(len(self.expert), size=min(self.n_centres, len(self.expert)), replace=False)
        past = np.flatnonzero((rounds >= 0) & (rounds < self.current_round))
        l_idx = self.rng.choice(past, size=min(self.n_centres, len(past)), replace=False) if len(past) else past
        rows, envs = np.divmod(l_idx, self.n_envs)
        learner_centres = self._features(self.observations[rows, envs], self.actions[rows, envs])
        self._centres = (self._expert_feats[e_idx], learner_centres)
        self.expert_rewards[:] = self._kernel_rewards(self._expert_feats).numpy()
        if n:
            feats = self._features(self.observations[:n].reshape(n * self.n_envs, *self.obs_shape), self.actions[:n].reshape(n * self.n_envs, -1))
            self.rewards[:n] = self._kernel_rewards(feats).numpy().reshape(n, self.n_envs)

    def _kernel_rewards(self, feats: torch.Tensor) -> torch.Tensor:
        expert_c, learner_c = self._centres
        return gaussian_kernel_rewards(feats, expert_c, learner_c, self.bandwidth, scale=1.0)

    def end_round(self) -> None:
        """Start the next round: the rows so far become earlier rounds' data; relabel all rows."""
        self.current_round += 1
        self.relabel()

    # SB3's interface ----------------------------------------------------------------------------

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        """Store the learner's step with the current round; the env's reward is replaced by the
        label (0 for the current round under SQIL and AdRIL's indicator kernel)."""
        pos = self.pos
        if self.labels == "adril" and self.kernel == "gaussian":
            feats = self._features(np.asarray(obs).reshape(self.n_envs, *self.obs_shape), np.asarray(action).reshape(self.n_envs, -1))
            label = self._kernel_rewards(feats).numpy()
        else:
            label = np.zeros(self.n_envs, dtype=np.float32)
        super().add(obs, next_obs, action, label, done, infos)
        self.rounds[pos] = self.current_round
        self.n_steps_added += 1
        if self.round_length is not None and self.n_steps_added % self.round_length == 0:
            self.end_round()

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        """A batch of expert and learner rows (see ``sampling``) from the buffer's generator."""
        n_expert, n_learner = len(self.expert), self.n_learner
        if self.sampling == "balanced" and n_learner > 0:
            k = int(round(self.expert_fraction * batch_size))
            e_idx = self.rng.integers(0, n_expert, size=k)
            l_idx = self.rng.integers(0, n_learner, size=batch_size - k)
        else:
            idx = self.rng.integers(0, n_expert + n_learner, size=batch_size)
            e_idx, l_idx = idx[idx < n_expert], idx[idx >= n_expert] - n_expert
        return self._gather(e_idx, l_idx, env)

    def _gather(self, e_idx: np.ndarray, l_idx: np.ndarray, env=None) -> ReplayBufferSamples:
        rows, envs = np.divmod(l_idx, self.n_envs)
        ex = self.expert
        obs = np.concatenate([ex.obs[e_idx], self.observations[rows, envs].astype(np.float32)])
        next_obs = np.concatenate([ex.next_obs[e_idx], self.next_observations[rows, envs].astype(np.float32)])
        actions = np.concatenate([ex.acts[e_idx], self.actions[rows, envs]])
        # SB3's rule: a time-limit cut is not a terminal state (handle_timeout_termination).
        dones = np.concatenate([ex.dones[e_idx], self.dones[rows, envs] * (1 - self.timeouts[rows, envs])])
        rewards = np.concatenate([self.expert_rewards[e_idx], self.rewards[rows, envs]])
        data = (
            self._normalize_obs(obs, env),
            actions,
            self._normalize_obs(next_obs, env),
            dones.reshape(-1, 1),
            self._normalize_reward(rewards.reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))

    # checkpoints ---------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides later samples and labels (the stored part of the arrays only)."""
        n = self.buffer_size if self.full else self.pos
        state = {
            "pos": self.pos,
            "full": self.full,
            "current_round": self.current_round,
            "n_steps_added": self.n_steps_added,
            "rng": self.rng.bit_generator.state,
            "expert_rewards": self.expert_rewards.copy(),
            "n_expert": len(self.expert),
        }
        for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "rounds"):
            state[name] = getattr(self, name)[:n].copy()
        if self._centres is not None:
            state["centres"] = self._centres
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["n_expert"]) != len(self.expert):
            raise DataError(f"checkpoint has {state['n_expert']} expert rows, the buffer {len(self.expert)}: different demonstrations")
        n = len(state["rounds"])
        for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "rounds"):
            getattr(self, name)[:n] = state[name]
        self.pos, self.full = int(state["pos"]), bool(state["full"])
        self.current_round, self.n_steps_added = int(state["current_round"]), int(state["n_steps_added"])
        self.rng.bit_generator.state = state["rng"]
        self.expert_rewards[:] = state["expert_rewards"]
        self._centres = state.get("centres", self._centres)

    def stats(self) -> dict[str, float]:
        """Per-round metrics: the round, row counts and the rewards' spread."""
        n = self.buffer_size if self.full else self.pos
        r = self.rewards[:n]
        return {
            "round": float(self.current_round),
            "buffer_learner_rows": float(self.n_learner),
            "buffer_expert_rows": float(len(self.expert)),
            "reward_expert": float(self.expert_rewards.mean()),
            "reward_learner_min": float(r.min()) if n else 0.0,
            "reward_learner_mean": float(r.mean()) if n else 0.0,
        }
