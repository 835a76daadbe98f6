"""GAIL: Generative Adversarial Imitation Learning (Ho and Ermon 2016; Table 8).

SB3's PPO is the generator, on a vector env whose reward is replaced with ``-log(1 - D(s, a))``
(``GAILState.reward``, ``moma.game.online.gail_reward``; the wrapper is
``moma.algorithms.sb3_glue.RewardWrapper``), D being the probability that (s, a) is the
expert's. After each PPO rollout (``GAIL.after_rollout``) the discriminator (an MLP
256 x 256 on expert-normalised s and a in [-1, 1], one-hot when discrete) takes logistic-regression
steps on batches of ``expert_batch_size`` expert and as many generator pairs of that rollout, as
the authors' ``imitation`` version did; its metrics go to the learner's next point. PPO's
``train()`` is untouched; only its env's reward changes.

Early termination (Ant, LunarLander) needs nothing special: the wrapper rewards each step, and PPO
treats termination (no bootstrap) and time limits (bootstrap from the final observation) itself, so
episodes of any length mix freely in a rollout.

    moma train gail --env HalfCheetahBulletEnv-v0 \\
        --demos ../shared/data/paper-experts/HalfCheetahBulletEnv-v0/demos.npz --trusted --n-trajectories 5
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import torch

from moma.algorithms.online import OnlineLearner
from moma.config import field
from moma.errors import ConfigError
from moma.game.online import gail_discriminator_loss, gail_reward
from moma.nets import mlp

NAME = "gail"


@dataclasses.dataclass(frozen=True)
class Config:
    """GAIL's settings: Table 8 and what the authors' code (imitation + SB3 PPO) left at defaults."""

    steps: int = field(500_000, "environment steps (C.2: online learners train for 500k)")
    n_trajectories: int = field(5, "expert trajectories when the spec names none (C.2: 5 for HalfCheetah)")
    eval_every: int = field(25_000, "environment steps between evaluations")
    eval_episodes: int = field(10, "C.2: 10 trajectories per point")
    n_steps: int = field(1024, "Table 8: PPO steps per env copy per rollout")
    n_envs: int = field(8, "the authors' code: make_vec_env(env, n_envs=8)")
    expert_batch_size: int = field(32, "Table 8: expert pairs per discriminator batch")
    f_updates_per_round: int = field(2, "imitation's default n_disc_updates_per_round, as the authors ran it")
    f_hidden: tuple[int, ...] = field((256, 256), "the authors' code: ActObsMLP hid_sizes=(256, 256)")
    lr_f: float = field(1e-3, "imitation's default (Adam's default learning rate)")
    hidden: tuple[int, ...] = field((256, 256), "the authors' code: PPO net_arch=[256, 256]")
    hidden_discrete: tuple[int, ...] = field((64, 64), "the authors' code: 64 x 64 for discrete tasks")
    lr: float = field(3e-4, "SB3's PPO default")
    batch_size: int = field(64, "SB3's PPO default")
    n_epochs: int = field(10, "SB3's PPO default")
    gamma: float = field(0.99, "SB3's PPO default")
    gae_lambda: float = field(0.95, "SB3's PPO default")
    ent_coef: float = field(0.0, "SB3's PPO default")

    def __post_init__(self):
        for name in ("steps", "eval_every", "eval_episodes", "n_steps", "n_envs", "expert_batch_size", "f_updates_per_round", "batch_size", "n_epochs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"gail: {name} must be at least 1, got {getattr(self, name)}")


class Discriminator(torch.nn.Module):
    """D(s, a) logits: an MLP on expert-normalised observations and actions (unit Box or one-hot)."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, hidden, obs_mean, obs_std):
        super().__init__()
        self.discrete = isinstance(action_space, gym.spaces.Discrete)
        self.n_act = int(action_space.n) if self.discrete else int(np.prod(action_space.shape))
        if not self.discrete:
            self.register_buffer("act_low", torch.as_tensor(action_space.low, dtype=torch.float32).reshape(-1))
            self.register_buffer("act_high", torch.as_tensor(action_space.high, dtype=torch.float32).reshape(-1))
        self.register_buffer("obs_mean", torch.as_tensor(obs_mean, dtype=torch.float32))
        self.register_buffer("obs_std", torch.as_tensor(obs_std, dtype=torch.float32))
        self.net = mlp(int(np.prod(observation_space.shape)) + self.n_act, 1, hidden, "relu")

    def features(self, obs: torch.Tensor, acts: torch.Tensor) -> torch.Tensor:
        obs = (obs.reshape(len(obs), -1).float() - self.obs_mean) / self.obs_std
        if self.discrete:
            acts = torch.nn.functional.one_hot(acts.reshape(-1).long(), self.n_act).float()
        else:
            acts = acts.reshape(len(acts), -1).float()
            acts = 2.0 * (acts.clamp(self.act_low, self.act_high) - self.act_low) / (self.act_high - self.act_low) - 1.0
        return torch.cat([obs, acts], 1)

    def forward(self, obs: torch.Tensor, acts: torch.Tensor) -> torch.Tensor:
        return self.net(self.features(obs, acts)).reshape(-1)


class GAILState:
    """The discriminator, its optimiser, the expert pairs and the sampling generator."""

    def __init__(self, cfg: Config, dataset, observation_space, action_space, seed: int):
        obs, acts = dataset.pairs()
        norm = dataset.obs_normalizer()
        self.cfg = cfg
        self.expert_obs = torch.as_tensor(obs, dtype=torch.float32)
        self.expert_acts = torch.as_tensor(acts)
        torch.manual_seed(seed)
        self.disc = Discriminator(observation_space, action_space, cfg.f_hidden, norm.mean, norm.std + 1e-8)
        self.opt = torch.optim.Adam(self.disc.parameters(), lr=cfg.lr_f)
        self.gen = torch.Generator().manual_seed(seed + 1)
        self.wrapper = None  # the reward wrapper (sb3_glue.RewardWrapper): the rollout's pairs

    def reward(self, obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """The generator's reward ``-log(1 - D(s, a))`` of each pair, (n,) float32."""
        with torch.no_grad():
            return gail_reward(self.disc(torch.as_tensor(obs), torch.as_tensor(acts))).numpy().astype(np.float32)

    def train_discriminator(self) -> dict[str, float]:
        obs, acts = self.wrapper.take_pairs()
        obs, acts = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(acts)
        b = self.cfg.expert_batch_size
        metrics: dict[str, float] = {}
        for _ in range(self.cfg.f_updates_per_round):
            e = torch.randint(0, len(self.expert_obs), (b,), generator=self.gen)
            g = torch.randint(0, len(obs), (b,), generator=self.gen)
            loss, metrics = gail_discriminator_loss(self.disc(self.expert_obs[e], self.expert_acts[e]), self.disc(obs[g], acts[g]))
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        return metrics

    def state_dict(self) -> dict:
        return {"disc": self.disc.state_dict(), "opt": self.opt.state_dict(), "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.disc.load_state_dict(state["disc"])
        self.opt.load_state_dict(state["opt"])
        self.gen.set_state(state["gen"])


class GAIL(OnlineLearner):
    """GAIL as a moma learner: ``GAIL(env, demos=..., config=GAIL.Config(...), seed=0).learn(n)``."""

    name = NAME
    Config = Config

    def build(self):
        """PPO on the reward-wrapped vector env, and the discriminator (``GAILState``)."""
        from stable_baselines3 import PPO

        from moma.algorithms.sb3_glue import RewardWrapper, make_sb3_vec_env

        cfg = self.config
        gail = GAILState(cfg, self.demos, self.observation_space, self.action_space, self.seed)
        venv = RewardWrapper(make_sb3_vec_env(self.env_id, cfg.n_envs), gail.reward)
        gail.wrapper = venv
        hidden = cfg.hidden_discrete if isinstance(self.action_space, gym.spaces.Discrete) else cfg.hidden
        model = PPO(
            "MlpPolicy", venv, n_steps=cfg.n_steps, learning_rate=cfg.lr, batch_size=cfg.batch_size,
            n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
            policy_kwargs=dict(net_arch=list(hidden)), seed=self.seed, device=self.device, verbose=0,
        )
        return model, gail

    def after_rollout(self) -> None:
        """``f_updates_per_round`` discriminator steps on the rollout just collected."""
        self.record(self.extra.train_discriminator())
