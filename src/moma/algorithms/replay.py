"""The imitation replay buffer: SB3's ``ReplayBuffer`` for the learner's rows, the expert's rows
kept apart, a round field of its own, and the rewards of a labeler as the rewards SB3 samples.

- ``ExpertRows`` / ``expert_rows``: a ``Dataset``'s transitions as a replay buffer stores them.
- ``Labeler``: what the buffer asks of an imitation reward (SQIL's in ``moma.algorithms.sqil``,
  AdRIL's in ``moma.algorithms.adril``); a new reward is a new labeler, and nothing else.
- ``ImitationReplayBuffer``: the expert rows are never overwritten when the circular buffer wraps;
  ``rounds`` gives the round that produced each learner row (``EXPERT_ROUND`` for expert rows);
  the labeler's rewards are recomputed for the whole buffer at the end of every round of
  ``round_length`` environment steps. Sampling is "standard" (uniform over expert and learner
  rows) or "balanced" (a fixed fraction of each batch from the expert rows), from the buffer's own
  seeded generator (checkpointed with it).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from moma.errors import ConfigError, DataError
from moma.game.online import EXPERT_ROUND, SAMPLINGS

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


# -- the labels -----------------------------------------------------------------------------------


@runtime_checkable
class Labeler(Protocol):
    """The reward of an ``ImitationReplayBuffer``'s rows (SQIL's, AdRIL's, a variant's).

    The buffer calls, with itself as ``buffer`` (its ``expert`` rows, its arrays and ``rounds``
    up to ``buffer.size()``, ``current_round``, ``n_envs`` and its generator ``rng``):

    - ``setup(buffer)`` once, before the first labels: at the buffer's first ``relabel``, ``add``,
      ``sample`` or ``stats``, so that a subclass of the buffer has finished its ``__init__``;
    - ``relabel(buffer)`` then, and at the end of every round: the rewards of all expert rows,
      (N_E,), and of the stored learner rows, (buffer.size(), n_envs);
    - ``label(buffer, obs, action)`` for each step added: its reward until the next relabel,
      (n_envs,) (obs (n_envs, *obs_shape), action (n_envs, act_dim), as SB3 adds them).

    A labeler that draws random numbers draws them from ``buffer.rng``, which the buffer
    checkpoints; ``state_dict()`` / ``load_state_dict(state)`` hold whatever else decides later
    labels (plain data and tensors; ``{}`` for none).
    """

    def setup(self, buffer: "ImitationReplayBuffer") -> None: ...

    def relabel(self, buffer: "ImitationReplayBuffer") -> tuple[np.ndarray, np.ndarray]: ...

    def label(self, buffer: "ImitationReplayBuffer", obs: np.ndarray, action: np.ndarray) -> np.ndarray: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


# -- the replay buffer ----------------------------------------------------------------------------


class ImitationReplayBuffer(ReplayBuffer):
    """SB3 ``ReplayBuffer`` with expert rows, a round field and a labeler's rewards.

    Pass it as ``replay_buffer_class`` with ``replay_buffer_kwargs=dict(expert=..., labeler=...)``
    (``moma.algorithms.sb3_glue.make_offpolicy_learner`` does).

    expert: the expert rows (kept in arrays of their own, never overwritten).
    labeler: the rewards (a ``Labeler``), e.g. ``moma.algorithms.sqil.SQILLabels()``.
    sampling: "standard" (uniform over expert and learner rows) or "balanced" (exactly
        ``round(expert_fraction * batch_size)`` expert rows per batch, the rest learner rows).
    round_length: environment steps per round (AdRIL's f_update_every); None: a single round.
    seed: the buffer's generator (sampling, and a labeler's random numbers).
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
        labeler: Labeler,
        sampling: str = "balanced",
        expert_fraction: float = 0.5,
        round_length: int | None = None,
        seed: int = 0,
    ):
        if optimize_memory_usage:
            raise ConfigError("ImitationReplayBuffer does not support optimize_memory_usage")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        if not isinstance(labeler, Labeler):
            raise ConfigError(f"labeler must have setup, relabel, label, state_dict and load_state_dict (moma.algorithms.replay.Labeler), "
                              f"got {type(labeler).__name__}")
        if sampling not in SAMPLINGS:
            raise ConfigError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
        if round_length is not None and round_length < 1:
            raise ConfigError(f"round_length (f_update_every) must be at least 1, got {round_length}")
        if len(expert) == 0:
            raise DataError("ImitationReplayBuffer: no expert transitions")
        self.expert = ExpertRows(
            obs=np.asarray(expert.obs, dtype=np.float32).reshape(len(expert), *self.obs_shape),
            acts=np.asarray(expert.acts).reshape(len(expert), self.action_dim).astype(self.actions.dtype),
            next_obs=np.asarray(expert.next_obs, dtype=np.float32).reshape(len(expert), *self.obs_shape),
            dones=np.asarray(expert.dones, dtype=np.float32).reshape(len(expert)),
            n_trajectories=expert.n_trajectories,
        )
        self.labeler, self.sampling, self.expert_fraction = labeler, sampling, float(expert_fraction)
        self.round_length = round_length
        # The round that produced each learner row: a field of its own (STYLE.md, 4).
        self.rounds = np.full((self.buffer_size, self.n_envs), EXPERT_ROUND - 1, dtype=np.int32)
        self.expert_rewards = np.zeros(len(expert), dtype=np.float32)
        self.current_round = 0
        self.n_steps_added = 0  # environment steps (calls of add) so far
        self.rng = np.random.default_rng(seed)
        # The labeler's setup and the first relabel wait for the buffer's first use.
        self.labelled, self._set_up = False, False

    # labels -------------------------------------------------------------------------------------

    @property
    def n_learner(self) -> int:
        """Learner rows stored (each env copy's row counts)."""
        return self.size() * self.n_envs

    def relabel(self) -> None:
        """Recompute the reward of every stored row (expert and learner) with the labeler (set up
        first, the first time)."""
        self._setup()
        self.labelled = True
        n = self.size()
        expert, learner = self.labeler.relabel(self)
        self.expert_rewards[:] = expert
        self.rewards[:n] = learner

    def _setup(self) -> None:
        if not self._set_up:
            self._set_up = True
            self.labeler.setup(self)

    def _ready(self) -> None:
        if not self.labelled:
            self.relabel()

    def end_round(self) -> None:
        """Start the next round: the rows so far become earlier rounds' data; relabel all rows."""
        self.current_round += 1
        self.relabel()

    # SB3's interface ----------------------------------------------------------------------------

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        """Store the learner's step with the current round; the env's reward is replaced by the
        labeler's."""
        self._ready()
        pos = self.pos
        label = self.labeler.label(self, obs, action)
        super().add(obs, next_obs, action, label, done, infos)
        self.rounds[pos] = self.current_round
        self.n_steps_added += 1
        if self.round_length is not None and self.n_steps_added % self.round_length == 0:
            self.end_round()

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        """A batch of expert and learner rows (see ``sampling``) from the buffer's generator."""
        self._ready()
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
        """Everything that decides later samples and labels (the stored part of the arrays only,
        and the labeler's state)."""
        n = self.size()
        state = {
            "pos": self.pos,
            "full": self.full,
            "current_round": self.current_round,
            "n_steps_added": self.n_steps_added,
            "rng": self.rng.bit_generator.state,
            "expert_rewards": self.expert_rewards.copy(),
            "n_expert": len(self.expert),
            "labelled": self.labelled,
            "labeler": self.labeler.state_dict(),
        }
        for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "rounds"):
            state[name] = getattr(self, name)[:n].copy()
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
        # Checkpoints from before labelers were always labelled, and kept the labels' own state
        # (the Gaussian kernel's "centres") among the buffer's keys.
        self.labelled = bool(state.get("labelled", True))
        if self.labelled:
            self._setup()
        self.labeler.load_state_dict(state["labeler"] if "labeler" in state else state)

    def stats(self) -> dict[str, float]:
        """Per-round metrics: the round, row counts and the rewards' spread."""
        self._ready()
        n = self.size()
        r = self.rewards[:n]
        return {
            "round": float(self.current_round),
            "buffer_learner_rows": float(self.n_learner),
            "buffer_expert_rows": float(len(self.expert)),
            "reward_expert": float(self.expert_rewards.mean()),
            "reward_learner_min": float(r.min()) if n else 0.0,
            "reward_learner_mean": float(r.mean()) if n else 0.0,
        }
