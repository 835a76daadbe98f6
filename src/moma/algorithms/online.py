"""The online family (GAIL, SQIL, AdRIL): a Stable-Baselines3 algorithm plus a change to its data.

SQIL and AdRIL pass ``moma.algorithms.replay.ImitationReplayBuffer`` as SAC's (or DQN's)
``replay_buffer_class``; GAIL wraps PPO's vector env with a reward wrapper. SB3's ``train()`` is
never copied or overridden (STYLE.md, 4); the SB3 glue (building the learners, their policies and
state, the callbacks) is ``moma.algorithms.sb3_glue``.

- ``OffPolicyConfig``: the settings SQIL and AdRIL share (SAC's Tables 9 and 10, soft Q-learning).
- ``OnlineLearner``: the family's ``moma.training.Learner``; ``learn(n)`` takes n environment
  steps in one SB3 ``learn`` call, with a point at the start of every rollout.
- ``RestartCallback`` (with ``restart_every``): what the authors' loop of repeated ``learn()`` calls
  does at each call (envs reset, SB3's random warm-up, the learning-rate schedule restarted), in
  one ``learn()``; AdRIL's default, once per round.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from stable_baselines3.common.callbacks import BaseCallback

from moma.algorithms.replay import KERNELS, LABELS, SAMPLINGS, ExpertRows, ImitationReplayBuffer, expert_rows  # noqa: F401
from moma.algorithms.sb3_glue import (  # noqa: F401  (the online family's pieces, importable from here)
    LinearSchedule,
    PointCallback,
    RestartCallback,
    boltzmann_dqn_policy,
    load_model_state,
    make_offpolicy_learner,
    make_sb3_vec_env,
    model_state,
    reset_training_envs,
    to_moma_policy,
)
from moma.config import field
from moma.errors import ConfigError
from moma.seeding import boundary_seed
from moma.training.learner import Learner

# -- the learners' settings ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class OffPolicyConfig:
    """Settings shared by SQIL and AdRIL: SAC for continuous actions (Tables 9 and 10), soft
    Q-learning (DQN with a Boltzmann policy) for discrete ones (the authors' SQLPolicy)."""

    def __post_init__(self):
        check_offpolicy_config(self)

    total_timesteps: int = field(500_000, "environment steps (C.2: online learners train for 500k)")
    n_trajectories: int = field(5, "expert trajectories when the spec names none (C.2: 5 for HalfCheetah)")
    sampling: str = field("balanced", "\"standard\" (uniform over all rows) or \"balanced\" (expert_fraction)", choices=SAMPLINGS)
    expert_fraction: float = field(0.5, "share of each batch drawn from expert rows when balanced")
    eval_freq: int = field(25_000, "environment steps between evaluations (the paper's curves)")
    eval_episodes: int = field(10, "C.2: \"we average the cumulative reward of 10 trajectories\"")
    # SAC (continuous actions)
    gamma: float = field(0.98, "Tables 9 and 10")
    tau: float = field(0.02, "Tables 9 and 10")
    train_freq: int = field(64, "Tables 9 and 10")
    gradient_steps: int = field(64, "Tables 9 and 10")
    learning_rate: float = field(7.3e-4, "Tables 9 and 10: linear schedule from 7.3e-4")
    lr_schedule: str = field("linear", "\"linear\" (to 0 at total_timesteps, or at each restart) or \"constant\"", choices=("linear", "constant"))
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
    if not 0.0 < cfg.expert_fraction < 1.0:
        raise ConfigError(f"expert_fraction must be in (0, 1), got {cfg.expert_fraction}")
    for name in ("total_timesteps", "eval_freq", "eval_episodes", "train_freq", "gradient_steps", "batch_size", "buffer_size"):
        if getattr(cfg, name) < 1:
            raise ConfigError(f"{name} must be at least 1, got {getattr(cfg, name)}")
    if cfg.temperature <= 0:
        raise ConfigError(f"temperature must be positive, got {cfg.temperature}")
    if cfg.restart_every is not None and cfg.restart_every < 1:
        raise ConfigError(f"restart_every must be None or at least 1, got {cfg.restart_every}")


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

    def __init__(self, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None, seed: int = 0,
                 device: Any = "cpu"):
        super().__init__(env, demos=demos, expert=expert, config=config, seed=seed, device=device)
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
        schedule = getattr(self.model, "learning_rate", None)
        if isinstance(schedule, LinearSchedule) and schedule.period is not None:
            # SB3's progress is over this learn() call (its total is num_timesteps + n): the
            # restarting schedule maps it back to environment steps with that total
            schedule.total = end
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
        return make_offpolicy_learner(self.env_id, self.config, self.seed, kwargs, device=self.device), None
