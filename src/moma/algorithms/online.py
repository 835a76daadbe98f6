"""What GAIL, SQIL and AdRIL share: expert data in a replay buffer, evaluation, checkpoints.

Each online learner is a Stable-Baselines3 algorithm plus a data transform (STYLE.md, 4): SQIL and
AdRIL pass ``ImitationReplayBuffer`` as SAC's (or DQN's) ``replay_buffer_class``, GAIL wraps PPO's
vector env with a reward wrapper. SB3's ``train()`` is never copied or overridden.

- ``ImitationReplayBuffer``: SB3's ``ReplayBuffer`` for the learner's rows, plus the expert rows kept
  apart (never overwritten when the circular buffer wraps) and a ``rounds`` field of its own giving
  the round that produced each learner row (``EXPERT_ROUND`` for expert rows). The rewards SB3
  samples are labels the buffer computes: SQIL's (expert 1, learner 0) or AdRIL's equation (5),
  recomputed for the whole buffer, vectorised, at the end of every round of ``round_length``
  environment steps. Sampling is "standard" (uniform over expert and learner rows) or "balanced"
  (a fixed fraction, 1/2 by default, of each batch from the expert rows), from the buffer's own
  seeded generator (checkpointed with it).
- ``OnlineCallback``: evaluation every ``eval_freq`` environment steps (10 episodes, as the paper),
  a checkpoint of the whole state at each evaluation, progress, and a per-round metrics row.
- ``RestartCallback`` (with ``restart_every``): what the authors' loop of repeated ``learn()`` calls
  does at each call (envs reset, SB3's random warm-up, the learning-rate schedule restarted), in
  one ``learn()``; AdRIL's default, once per round.
- ``run_learner``: resume from the run's checkpoint (or start fresh), learn, evaluate at the end,
  save the final policy as a ``MomaPolicy``.

Resume is exact: a checkpoint is taken at the start of a rollout (after SB3's last update), and the
training env copies are reset there with a seed derived from the run's seed and the checkpoint's
index, in the uninterrupted run as in a resumed one. The episode that was running is cut there (its
last stored transition keeps done=False, so SAC bootstraps through it as for a time limit). A
physics engine's mid-episode state cannot be saved in general; this way a resumed run makes
the same later updates as an uninterrupted one, for any environment.
"""

from __future__ import annotations

import dataclasses
import random
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from moma.config import field
from moma.errors import ConfigError, DataError
from moma.seeding import boundary_seed, restart_seed
from moma.training.learner import Learner
from moma.game.online import EXPERT_ROUND, adril_rewards, gaussian_kernel_rewards, sqil_rewards

SAMPLINGS = ("standard", "balanced")
LABELS = ("sqil", "adril")
KERNELS = ("indicator", "gaussian")

# Counters of SB3 algorithms that decide later updates (learning-rate progress, DQN's target
# updates and exploration); saved and restored by name where the algorithm has them.
_COUNTERS = ("num_timesteps", "_episode_num", "_n_updates", "_n_calls", "exploration_rate", "_current_progress_remaining", "learning_starts")


# -- the learners' settings ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class OffPolicyConfig:
    """Settings shared by SQIL and AdRIL: SAC for continuous actions (Tables 9 and 10), soft
    Q-learning (DQN with a Boltzmann policy) for discrete ones (the authors' SQLPolicy)."""

    def __post_init__(self):
        check_offpolicy_config(self)

    total_timesteps: int = field(500_000, "environment steps (C.2: online learners train for 500k)")
    n_trajectories: int = field(5, "expert trajectories when the spec names none (C.2: 5 for HalfCheetah)")
    sampling: str = field("balanced", "\"standard\" (uniform over all rows) or \"balanced\" (expert_fraction)")
    expert_fraction: float = field(0.5, "share of each batch drawn from expert rows when balanced")
    eval_freq: int = field(25_000, "environment steps between evaluations (the paper's curves)")
    eval_episodes: int = field(10, "C.2: \"we average the cumulative reward of 10 trajectories\"")
    # SAC (continuous actions)
    gamma: float = field(0.98, "Tables 9 and 10")
    tau: float = field(0.02, "Tables 9 and 10")
    train_freq: int = field(64, "Tables 9 and 10")
    gradient_steps: int = field(64, "Tables 9 and 10")
    learning_rate: float = field(7.3e-4, "Tables 9 and 10: linear schedule from 7.3e-4")
    lr_schedule: str = field("linear", "\"linear\" (to 0 at total_timesteps, or at each restart) or \"constant\"")
    # None: one SB3 learn() call for the whole run. N: what the authors' code does, which calls
    # learn() anew every N env steps (AdRIL: 1250, one round; SQIL: 25,000, one evaluation): each
    # call restarts the linear schedule from learning_rate, resets the envs and takes
    # learning_starts random-action steps without updates (``RestartCallback``).
    restart_every: int | None = None
    hidden: tuple[int, ...] = field((256, 256), "C.2: 256 x 2 ReLU for every learner")
    batch_size: int = field(256, "SB3's SAC default (the authors kept it)")
    buffer_size: int = field(1_000_000, "SB3's default (the authors kept it); learner rows only")
    learning_starts: int = field(100, "SB3's default (the authors kept it)")
    ent_coef: str = field("auto", "the authors' code: ent_coef='auto'")
    # soft Q-learning (discrete actions): SB3's DQN defaults with the authors' changes
    discrete_hidden: tuple[int, ...] = field((64, 64), "the authors' code: net_arch=[64, 64]")
    dqn_learning_rate: float = field(1e-4, "SB3's DQN default")
    dqn_gamma: float = field(0.99, "SB3's DQN default (the authors did not change it)")
    dqn_batch_size: int = field(32, "SB3's DQN default")
    dqn_train_freq: int = field(4, "SB3's DQN default")
    dqn_target_update_interval: int = field(10_000, "SB3's DQN default")
    dqn_learning_starts: int = field(1, "the authors' code: learning_starts=1")
    temperature: float = field(1.0, "Boltzmann policy: pi(a|s) proportional to exp(Q(s, a) / temperature)")


def check_offpolicy_config(cfg: OffPolicyConfig) -> None:
    if cfg.sampling not in SAMPLINGS:
        raise ConfigError(f"sampling must be one of {SAMPLINGS}, got {cfg.sampling!r}")
    if not 0.0 < cfg.expert_fraction < 1.0:
        raise ConfigError(f"expert_fraction must be in (0, 1), got {cfg.expert_fraction}")
    if cfg.lr_schedule not in ("linear", "constant"):
        raise ConfigError(f"lr_schedule must be 'linear' or 'constant', got {cfg.lr_schedule!r}")
    for name in ("total_timesteps", "eval_freq", "eval_episodes", "train_freq", "gradient_steps", "batch_size", "buffer_size"):
        if getattr(cfg, name) < 1:
            raise ConfigError(f"{name} must be at least 1, got {getattr(cfg, name)}")
    if cfg.temperature <= 0:
        raise ConfigError(f"temperature must be positive, got {cfg.temperature}")
    if cfg.restart_every is not None and cfg.restart_every < 1:
        raise ConfigError(f"restart_every must be None or at least 1, got {cfg.restart_every}")


class LinearSchedule:
    """SB3 learning-rate schedule: ``initial * progress_remaining`` (1 at the start, 0 at the end).

    With ``period`` (and the run's ``total_timesteps``) it restarts every ``period`` env steps,
    as when SB3's ``learn(period)`` is called again and again: ``initial * (1 - t / period)``
    with t the steps since the last multiple of ``period``.
    """

    def __init__(self, initial: float, period: int | None = None, total_timesteps: int | None = None):
        if period is not None and (total_timesteps is None or period < 1):
            raise ValueError("a restarting LinearSchedule needs period >= 1 and total_timesteps")
        self.initial, self.period, self.total = float(initial), period, total_timesteps

    def __call__(self, progress_remaining: float) -> float:
        if self.period is None:
            return self.initial * progress_remaining
        steps = round((1.0 - progress_remaining) * self.total)  # SB3's progress is steps / total
        return self.initial * (1.0 - (steps % self.period) / self.period)


# -- expert data ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ExpertRows:
    """Expert transitions in the form a replay buffer stores them.

    obs, next_obs (N, *obs_shape) float32; acts (N, act_dim) float32 in SB3's buffer space (Box
    actions rescaled to [-1, 1], as SAC stores them) or (N, 1) int64 for Discrete; dones (N,)
    float32: 1 where s' is terminal (early termination; truncation is not termination).
    """

    obs: np.ndarray
    acts: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray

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
    weighting: AdRIL's "count" (equation 5) or "rounds" (the authors' code), see ``adril_weights``.
    reward_scale: factor on AdRIL's rewards; None: |D_E|, so that expert rows get 1 as in SQIL.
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
        )
        self.labels, self.sampling, self.expert_fraction = labels, sampling, float(expert_fraction)
        self.round_length, self.weighting, self.kernel = round_length, weighting, kernel
        self.reward_scale = float(len(expert) if reward_scale is None else reward_scale)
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
            n_past = int(((rounds >= 0) & (rounds < self.current_round)).sum())
            kw = dict(n_expert=len(self.expert), n_past=n_past, weighting=self.weighting, scale=self.reward_scale)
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


# -- soft Q-learning for discrete actions ---------------------------------------------------------


def boltzmann_dqn_policy(temperature: float = 1.0):
    """An SB3 ``DQNPolicy`` whose stochastic action is a sample of softmax(Q / temperature)
    (soft Q-learning's policy); deterministic prediction stays the argmax. DQN's epsilon is set
    to 0 by the learners, so all exploration comes from the Boltzmann policy."""
    from stable_baselines3.dqn.policies import DQNPolicy, QNetwork

    class BoltzmannQNetwork(QNetwork):
        def _predict(self, observation, deterministic: bool = True):
            q = self(observation)
            if deterministic:
                return q.argmax(dim=1).reshape(-1)
            return torch.distributions.Categorical(logits=q / temperature).sample()

    class BoltzmannDQNPolicy(DQNPolicy):
        def make_q_net(self) -> QNetwork:
            net_args = self._update_features_extractor(self.net_args, features_extractor=None)
            return BoltzmannQNetwork(**net_args).to(self.device)

    return BoltzmannDQNPolicy


def make_offpolicy_learner(env_id: str, cfg: OffPolicyConfig, seed: int, buffer_kwargs: dict, n_envs: int = 1):
    """SAC (Box actions) or soft Q-learning DQN (Discrete) on a DummyVecEnv, with
    ``ImitationReplayBuffer(**buffer_kwargs)`` as the replay buffer and no logger output yet."""
    from stable_baselines3 import DQN, SAC

    env = make_sb3_vec_env(env_id, n_envs)
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    kwargs = dict(replay_buffer_class=ImitationReplayBuffer, replay_buffer_kwargs=dict(buffer_kwargs, seed=seed), seed=seed, device="cpu", verbose=0)

    def schedule(initial: float):
        return LinearSchedule(initial, cfg.restart_every, cfg.total_timesteps) if cfg.lr_schedule == "linear" else initial

    if discrete:
        lr = schedule(cfg.dqn_learning_rate)
        return DQN(
            boltzmann_dqn_policy(cfg.temperature), env, learning_rate=lr, buffer_size=cfg.buffer_size,
            learning_starts=cfg.dqn_learning_starts, batch_size=cfg.dqn_batch_size, gamma=cfg.dqn_gamma,
            train_freq=cfg.dqn_train_freq, target_update_interval=cfg.dqn_target_update_interval,
            exploration_initial_eps=0.0, exploration_final_eps=0.0,
            policy_kwargs=dict(net_arch=list(cfg.discrete_hidden)), **kwargs,
        )
    lr = schedule(cfg.learning_rate)
    return SAC(
        "MlpPolicy", env, learning_rate=lr, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps, ent_coef=cfg.ent_coef,
        policy_kwargs=dict(net_arch=list(cfg.hidden)), **kwargs,
    )


def make_sb3_vec_env(env_id: str, n_envs: int = 1):
    """SB3's DummyVecEnv of moma environments, each in SB3's Monitor (episode statistics)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from moma.envs import make_env

    make_env(env_id).close()  # a clear ConfigError for an unknown id
    return DummyVecEnv([lambda: Monitor(make_env(env_id)) for _ in range(n_envs)])


# -- saving the policy ---------------------------------------------------------------------------


def to_moma_policy(model, meta: dict | None = None):
    """The learner's policy as a ``MomaPolicy`` (one file, one call to load): SAC's actor
    (tanh of the mean), DQN's Q-network (argmax) or PPO's actor (Gaussian or categorical)."""
    from stable_baselines3 import DQN, PPO, SAC

    from moma.nets import linear_layers
    from moma.policies import MomaPolicy

    obs_space, act_space = model.observation_space, model.action_space
    if isinstance(model, SAC):
        actor = model.actor
        layers = linear_layers(actor.latent_pi) + [actor.mu]
        pol = MomaPolicy(obs_space, act_space, hidden=tuple(layer.out_features for layer in layers[:-1]), activation="relu", head="deterministic", squash="tanh", meta=meta)
    elif isinstance(model, DQN):
        layers = linear_layers(model.q_net.q_net)
        pol = MomaPolicy(obs_space, act_space, hidden=tuple(layer.out_features for layer in layers[:-1]), activation="relu", head="categorical", meta=meta)
    elif isinstance(model, PPO):
        policy = model.policy
        layers = linear_layers(policy.mlp_extractor.policy_net) + [policy.action_net]
        act_fn = "tanh" if isinstance(policy.activation_fn(), torch.nn.Tanh) else "relu"
        discrete = isinstance(act_space, gym.spaces.Discrete)
        pol = MomaPolicy(obs_space, act_space, hidden=tuple(layer.out_features for layer in layers[:-1]), activation=act_fn,
                         head="categorical" if discrete else "gaussian", squash="none", meta=meta)
        if not discrete:
            with torch.no_grad():
                pol.log_std.copy_(policy.log_std.detach())
    else:
        raise TypeError(f"no MomaPolicy conversion for {type(model).__name__}")
    with torch.no_grad():
        for target, source in zip(linear_layers(pol.net), layers):
            target.weight.copy_(source.weight)
            target.bias.copy_(source.bias)
    pol.eval()
    return pol


# -- checkpoints ---------------------------------------------------------------------------------


def rng_state(model) -> dict[str, Any]:
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
        "action_space": model.action_space.np_random.bit_generator.state if model.action_space.np_random is not None else None,
    }


def set_rng_state(model, state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if state["action_space"] is not None:
        model.action_space.np_random.bit_generator.state = state["action_space"]


def model_state(model) -> dict[str, Any]:
    """SB3 learner state: every module and optimiser SB3 itself saves, its tensors (SAC's
    log_ent_coef), the counters that decide later updates, and the replay buffer when it has one."""
    from stable_baselines3.common.save_util import recursive_getattr

    names, tensors = model._get_torch_save_params()
    state = {
        "modules": {n: recursive_getattr(model, n).state_dict() for n in names},
        "tensors": {n: recursive_getattr(model, n).detach().clone() for n in (tensors or [])},
        "counters": {n: getattr(model, n) for n in _COUNTERS if hasattr(model, n)},
        "ep_info": list(model.ep_info_buffer or []),
        "rng": rng_state(model),
    }
    buffer = getattr(model, "replay_buffer", None)
    if isinstance(buffer, ImitationReplayBuffer):
        state["buffer"] = buffer.state_dict()
    return state


def load_model_state(model, state: dict[str, Any]) -> None:
    from stable_baselines3.common.save_util import recursive_getattr

    for name, sd in state["modules"].items():
        recursive_getattr(model, name).load_state_dict(sd)
    for name, value in state["tensors"].items():
        with torch.no_grad():
            recursive_getattr(model, name).copy_(value)
    for name, value in state["counters"].items():
        setattr(model, name, value)
    if "buffer" in state:
        model.replay_buffer.load_state_dict(state["buffer"])
    set_rng_state(model, state["rng"])


# -- the training loop ---------------------------------------------------------------------------


class PointCallback(BaseCallback):
    """The SB3 side of ``OnlineLearner.learn``: a point at the start of every rollout (after SB3's
    updates), progress at every step, and one metrics row per AdRIL round."""

    def __init__(self, learner: "OnlineLearner", callbacks, advance):
        super().__init__(verbose=0)
        self.learner, self.callbacks, self.advance = learner, callbacks, advance
        self.stop = False
        self._logged_round = 0

    def _on_training_start(self) -> None:
        if self.learner._restored_ep_info is not None:
            self.model.ep_info_buffer.extend(self.learner._restored_ep_info)
            self.learner._restored_ep_info = None
        self._logged_round = getattr(getattr(self.model, "replay_buffer", None), "current_round", 0)

    def _on_rollout_start(self) -> None:
        if self.callbacks.on_point(self.learner, self.model.num_timesteps, {}):
            self.stop = True

    def _on_step(self) -> bool:
        self.advance(self.training_env.num_envs)
        buffer = getattr(self.model, "replay_buffer", None)
        if isinstance(buffer, ImitationReplayBuffer) and buffer.current_round != self._logged_round:
            self._logged_round = buffer.current_round  # one metrics row per round (AdRIL's relabels)
            if self.learner.logger is not None:
                self.learner.logger.log(self.model.num_timesteps, buffer.stats())
        return not self.stop


class RestartCallback(BaseCallback):
    """What calling SB3's ``learn()`` anew every ``every`` env steps does (the authors' loop), in
    one ``learn()``: at the end of the rollout that crosses a multiple of ``every``, reset the
    training envs (seeded from the run's seed and the restart's index) and set SB3's own
    ``learning_starts`` ``warmup`` steps ahead, so that SB3 acts at random and makes no update for
    that many steps (the learning-rate schedule restarts by itself: ``LinearSchedule(period)``).
    Its only state is ``learning_starts``, checkpointed with SB3's counters."""

    def __init__(self, every: int, warmup: int, seed: int):
        super().__init__(verbose=0)
        self.every, self.warmup, self.seed = int(every), int(warmup), int(seed)
        self.restarts = 0

    def _on_training_start(self) -> None:
        self.restarts = self.model.num_timesteps // self.every

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        k = self.model.num_timesteps // self.every
        if k > self.restarts:
            self.restarts = k
            reset_training_envs(self.model, restart_seed(self.seed, k))
            self.model.learning_starts = self.model.num_timesteps + self.warmup


def reset_training_envs(model, seed: int) -> None:
    env = model.get_env()
    env.seed(seed)
    model._last_obs = env.reset()
    model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)


# -- the learner: moma's calling convention for the online family ------------------------------------


class OnlineLearner(Learner):
    """A learner that imitates by acting: a Stable-Baselines3 algorithm and moma's change to its data.

    ``learn(n)`` takes n environment steps (SB3's ``learn(n, reset_num_timesteps=False)``). Its
    points are the starts of SB3's rollouts. Subclasses implement ``build()`` -> (model, extra):
    the SB3 algorithm, and the learner's own state (GAIL's discriminator) or None, and
    ``sb3_callbacks()``.

    Checkpoints (``moma.training.train``) fall on evaluations, at the start of a rollout; the
    training envs are then reset with a seed from the run's seed and the checkpoint's index, in an
    uninterrupted run as in a resumed one (the episode that was running is cut there, its last
    transition keeping done=False, so SAC bootstraps through it as for a time limit). A physics
    engine's mid-episode state cannot be saved in general; this way a resumed run makes the same
    later updates as an uninterrupted one, for any environment.
    """

    unit = "env steps"
    needs = ("demos",)

    def __init__(self, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None, seed: int = 0):
        super().__init__(env, demos=demos, expert=expert, config=config, seed=seed)
        from moma.envs import env_spaces

        self.observation_space, self.action_space = env_spaces(self.env_id)
        self.demos.check_spaces(self.observation_space, self.action_space)
        self.model, self.extra = self.build()
        # SB3's learning_starts as built: restarts wait this long again (the model's own counter is
        # moved ahead at each restart, and restored with a checkpoint)
        self._warmup = int(getattr(self.model, "learning_starts", 0))
        self._boundaries = 0  # checkpoints taken
        self._restored_ep_info: list | None = None

    def build(self) -> tuple[Any, Any]:
        raise NotImplementedError

    def sb3_callbacks(self) -> list[BaseCallback]:
        """The learner's own SB3 callbacks, run after moma's (GAIL's discriminator steps)."""
        cfg = self.config
        if isinstance(cfg, OffPolicyConfig) and cfg.restart_every is not None:
            return [RestartCallback(cfg.restart_every, self._warmup, self.seed)]
        return []

    @property
    def step(self) -> int:
        return int(self.model.num_timesteps)

    def _learn(self, n: int, callbacks, progress: bool) -> None:
        from stable_baselines3.common.callbacks import CallbackList as SB3CallbackList

        from moma.console import progress_bar

        if self.logger is not None:
            self.model.set_logger(self.logger.sb3_logger())
        end = self.step + n
        with progress_bar(f"{self.name} {self.env_id}", end, enabled=progress) as advance:
            advance(self.step)
            point = PointCallback(self, callbacks, advance)
            self.model.learn(total_timesteps=n, callback=SB3CallbackList([point, *self.sb3_callbacks()]), log_interval=1,
                             reset_num_timesteps=False)

    def schedule(self):
        from moma.training.driver import Schedule

        c = self.config
        return Schedule(total=c.total_timesteps, eval_every=c.eval_freq, eval_episodes=c.eval_episodes,
                        checkpoint_every=c.eval_freq, at_start=True, nominal=True)

    def nominal_checkpoints(self) -> bool:
        return True

    def evaluation_policy(self):
        return self.model

    def on_evaluated(self, point: dict) -> None:
        buffer = getattr(self.model, "replay_buffer", None)
        if isinstance(buffer, ImitationReplayBuffer) and self.logger is not None:
            self.logger.log(self.step, buffer.stats())

    def prepare_checkpoint(self) -> None:
        self._boundaries += 1

    def after_checkpoint(self) -> None:
        reset_training_envs(self.model, boundary_seed(self.seed, self._boundaries))

    def after_resume(self) -> None:
        reset_training_envs(self.model, boundary_seed(self.seed, self._boundaries))

    @property
    def policy(self):
        return to_moma_policy(self.model, meta={"algorithm": self.name, "env_id": self.env_id, "seed": self.seed})

    def final_metrics(self) -> dict[str, float]:
        return {"env_steps": float(self.step)}

    def state_dict(self) -> dict[str, Any]:
        return {"model": model_state(self.model), "extra": None if self.extra is None else self.extra.state_dict(),
                "boundaries": self._boundaries}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_model_state(self.model, state["model"])
        self._restored_ep_info = list(state["model"]["ep_info"])
        if self.extra is not None and state.get("extra") is not None:
            self.extra.load_state_dict(state["extra"])
        self._boundaries = int(state["boundaries"])


class OffPolicyLearner(OnlineLearner):
    """SQIL and AdRIL: SAC (or soft Q-learning DQN) whose replay buffer is an
    ``ImitationReplayBuffer`` holding the expert's rows; ``buffer_kwargs(cfg, rows)`` says how it
    labels and samples them."""

    buffer_kwargs: Callable[[Any, ExpertRows], dict]

    def build(self):
        rows = expert_rows(self.demos, self.action_space)
        kwargs = type(self).buffer_kwargs(self.config, rows)
        return make_offpolicy_learner(self.env_id, self.config, self.seed, kwargs), None
