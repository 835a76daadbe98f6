"""The online family (GAIL, SQIL, AdRIL): a Stable-Baselines3 algorithm plus a change to its data.

SQIL and AdRIL give SAC (or DQN) moma's ``moma.algorithms.replay.ImitationReplayBuffer``, which
rewards its rows with a labeler (SQIL's in ``sqil.py``, AdRIL's in ``adril.py``); GAIL wraps
PPO's vector env with a reward wrapper. SB3's ``train()`` is never copied or overridden
(STYLE.md, 4); the SB3 glue (building the learners, their policies, state and metrics, the
callbacks) is ``moma.algorithms.sb3_glue``. This module imports neither, nor SB3, until a learner
is built, so that the Configs load without SB3.

- ``OffPolicyConfig``: the settings SQIL and AdRIL share (SAC's Tables 9 and 10, soft Q-learning).
- ``OnlineLearner``: the family's ``moma.training.Learner``; ``learn(n)`` takes n environment
  steps in one SB3 ``learn`` call, with a point at the start of every rollout and at the end.
- ``OffPolicyLearner``: SQIL's and AdRIL's, whose subclasses give their ``labeler()``.
- ``restart_every``: what the authors' loop of repeated ``learn()`` calls does at each call (envs
  reset, SB3's random warm-up, the learning-rate schedule restarted), in one ``learn()``
  (``moma.algorithms.sb3_glue.RestartCallback``); AdRIL's default, once per round.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from moma.config import field
from moma.errors import ConfigError
from moma.game.online import SAMPLINGS
from moma.seeding import boundary_seed
from moma.training.learner import Callback, Learner

if TYPE_CHECKING:  # pragma: no cover
    from moma.algorithms.replay import Labeler

# -- the learners' settings ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class OffPolicyConfig:
    """Settings shared by SQIL and AdRIL: SAC for continuous actions (Tables 9 and 10), soft
    Q-learning (DQN with a Boltzmann policy) for discrete ones (the authors' SQLPolicy)."""

    def __post_init__(self):
        check_offpolicy_config(self)

    steps: int = field(500_000, "environment steps (C.2: online learners train for 500k)")
    n_trajectories: int = field(5, "expert trajectories when the spec names none (C.2: 5 for HalfCheetah)")
    sampling: str = field("balanced", "\"standard\" (uniform over all rows) or \"balanced\" (expert_fraction)", choices=SAMPLINGS)
    expert_fraction: float = field(0.5, "share of each batch drawn from expert rows when balanced")
    eval_every: int = field(25_000, "environment steps between evaluations (the paper's curves)")
    eval_episodes: int = field(10, "C.2: \"we average the cumulative reward of 10 trajectories\"")
    # SAC (continuous actions)
    gamma: float = field(0.98, "Tables 9 and 10")
    tau: float = field(0.02, "Tables 9 and 10")
    train_freq: int = field(64, "Tables 9 and 10")
    gradient_steps: int = field(64, "Tables 9 and 10")
    lr: float = field(7.3e-4, "Tables 9 and 10: linear schedule from 7.3e-4")
    lr_schedule: str = field("linear", "\"linear\" (to 0 at steps, or at each restart) or \"constant\"", choices=("linear", "constant"))
    # None: one SB3 learn() call for the whole run. N: what the authors' code does, which calls
    # learn() anew every N env steps (AdRIL: 1250, one round; SQIL: 25,000, one evaluation): each
    # call restarts the linear schedule from lr, resets the envs and takes
    # learning_starts random-action steps without updates (``RestartCallback``).
    restart_every: int | None = None
    hidden: tuple[int, ...] = field((256, 256), "C.2: 256 x 2 ReLU for every learner")
    batch_size: int = field(256, "SB3's SAC default (the authors kept it)")
    buffer_size: int = field(1_000_000, "SB3's default (the authors kept it); learner rows only")
    learning_starts: int = field(100, "SB3's default (the authors kept it)")
    ent_coef: str = field("auto", "the authors' code: ent_coef='auto'")
    # soft Q-learning (discrete actions): SB3's DQN defaults with the authors' changes
    hidden_discrete: tuple[int, ...] = field((64, 64), "the authors' code: net_arch=[64, 64]")
    dqn_lr: float = field(1e-4, "SB3's DQN default")
    dqn_gamma: float = field(0.99, "SB3's DQN default (the authors did not change it)")
    dqn_batch_size: int = field(32, "SB3's DQN default")
    dqn_train_freq: int = field(4, "SB3's DQN default")
    dqn_target_update_interval: int = field(10_000, "SB3's DQN default")
    dqn_learning_starts: int = field(1, "the authors' code: learning_starts=1")
    temperature: float = field(1.0, "Boltzmann policy: pi(a|s) proportional to exp(Q(s, a) / temperature)")


def check_offpolicy_config(cfg: OffPolicyConfig) -> None:
    if not 0.0 < cfg.expert_fraction < 1.0:
        raise ConfigError(f"expert_fraction must be in (0, 1), got {cfg.expert_fraction}")
    for name in ("steps", "eval_every", "eval_episodes", "train_freq", "gradient_steps", "batch_size", "buffer_size"):
        if getattr(cfg, name) < 1:
            raise ConfigError(f"{name} must be at least 1, got {getattr(cfg, name)}")
    if cfg.temperature <= 0:
        raise ConfigError(f"temperature must be positive, got {cfg.temperature}")
    if cfg.restart_every is not None and cfg.restart_every < 1:
        raise ConfigError(f"restart_every must be None or at least 1, got {cfg.restart_every}")


# -- the learner: moma's calling convention for the online family ------------------------------------


class OnlineLearner(Learner):
    """A learner that imitates by acting: a Stable-Baselines3 algorithm and moma's change to its data.

    ``learn(n)`` takes n environment steps (SB3's ``learn(n, reset_num_timesteps=False)``, which
    runs whole rollouts: it may end past n, by less than one rollout). ``learn(a)`` then
    ``learn(b)`` makes the updates of ``learn(a + b)`` when a is a whole number of rollouts.
    ``callbacks`` may mix moma ``Callback``s with SB3 ``BaseCallback``s, which SB3 runs after
    moma's own (they share the model's logger, so what they record reaches the points).

    Its points are the starts of SB3's rollouts, and the end of ``learn``. Each carries the
    metrics recorded since the last point, the latest value of each: SB3's records (``rollout/``
    and ``time/`` keys, and its training losses as bare keys, which mean ``train/``), and the
    learner's own (the buffer's statistics and SAC's diagnostics at the end of each AdRIL round,
    GAIL's discriminator). The buffer's statistics come again at each boundary and at the end.

    Boundaries: at the first point at or past each multiple of the config's ``eval_every`` (step 0
    included) the training envs are reset with a seed from the run's seed and the boundary's index
    (the episode that was running is cut there, its last transition keeping done=False, so SAC
    bootstraps through it as for a time limit). ``moma.training.train`` evaluates and checkpoints
    on those same points, so a resumed run resets its envs as the uninterrupted one did there (a
    physics engine's mid-episode state cannot be saved in general) and makes the same later
    updates, and ``moma.train(learner, n)`` makes the updates of a plain ``learn(n)``.

    Subclasses implement ``build()`` -> (model, extra): the SB3 algorithm, and the learner's own
    state (GAIL's discriminator) or None; and may override ``sb3_callbacks()``,
    ``after_rollout()`` and ``statistics()``.
    """

    unit = "env steps"
    needs = ("demos",)

    def __init__(self, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None, seed: int = 0,
                 device: Any = "cpu"):
        super().__init__(env, demos=demos, expert=expert, config=config, seed=seed, device=device)
        from moma.algorithms.sb3_glue import collecting_logger
        from moma.envs import env_spaces

        self.observation_space, self.action_space = env_spaces(self.env_id)
        self.demos.check_spaces(self.observation_space, self.action_space)
        self.model, self.extra = self.build()
        # SB3's records go to the next point (``record``), never to a file of SB3's
        self._metrics: dict[str, float] = {}
        self.model.set_logger(collecting_logger(self.record))
        # SB3's learning_starts as built: restarts wait this long again (the model's own counter is
        # moved ahead at each restart, and restored with a checkpoint)
        self._warmup = int(getattr(self.model, "learning_starts", 0))
        self._boundaries = 0  # env resets at boundaries so far: the index of the last one's seed
        self._next_boundary = 0  # the env step at or past which the next boundary falls
        self._reset_at = -1  # the step of the last boundary reset
        self._off_boundary = False  # the checkpoint being taken is not on a boundary
        self._sb3_callbacks: list = []  # the SB3 callbacks of the current learn() call
        self._restored_ep_info: list | None = None

    def build(self) -> tuple[Any, Any]:
        raise NotImplementedError

    def sb3_callbacks(self) -> list:
        """The learner's own SB3 callbacks, run after moma's point callback (AdRIL's restarts)."""
        cfg = self.config
        if isinstance(cfg, OffPolicyConfig) and cfg.restart_every is not None:
            from moma.algorithms.sb3_glue import RestartCallback

            return [RestartCallback(cfg.restart_every, self._warmup, self.seed)]
        return []

    def after_rollout(self) -> None:
        """Called at the end of each SB3 rollout, before SB3's updates (GAIL trains its discriminator)."""

    def statistics(self) -> dict[str, float]:
        """Metrics of the learner's data, given at boundaries and at the end (the replay buffer's)."""
        return {}

    @property
    def step(self) -> int:
        return int(self.model.num_timesteps)

    def learn(self, n: int, callbacks: Sequence[Any] | Any = (), progress: bool = False):
        """Train for ``n`` more environment steps; ``callbacks``: moma ``Callback``s and SB3
        ``BaseCallback``s, in any mix. Returns self."""
        from stable_baselines3.common.callbacks import BaseCallback

        callbacks = [callbacks] if isinstance(callbacks, (Callback, BaseCallback)) else list(callbacks)
        ours = [c for c in callbacks if not isinstance(c, BaseCallback)]
        self._sb3_callbacks = [c for c in callbacks if isinstance(c, BaseCallback)]
        try:
            return super().learn(n, ours, progress)
        finally:
            self._sb3_callbacks = []

    def _learn(self, n: int, callbacks, progress: bool) -> None:
        from stable_baselines3.common.callbacks import CallbackList as SB3CallbackList

        from moma.algorithms.sb3_glue import PointCallback
        from moma.console import progress_bar

        with progress_bar(f"{self.name} {self.env_id}", self.step + n, enabled=progress) as advance:
            advance(self.step)
            point = PointCallback(self, callbacks, advance)
            sb3 = SB3CallbackList([point, *self.sb3_callbacks(), *self._sb3_callbacks])
            self.model.learn(total_timesteps=n, callback=sb3, log_interval=1, reset_num_timesteps=False)
        callbacks.on_point(self, self.step, self.at_point(end=True))

    def record(self, metrics: Mapping[str, float]) -> None:
        """Metrics for the next point (bare keys mean ``train/``); a later value of a key replaces
        an earlier one."""
        self._metrics.update(metrics)

    def at_point(self, end: bool = False) -> dict[str, float]:
        """What a point does (the start of a rollout; ``end``: the end of ``learn``): the boundary's
        env reset when one falls here, then the metrics since the last point (see the class)."""
        boundary = not end and self.step >= self._next_boundary
        if boundary:
            self._next_boundary += self.config.eval_every
            self._boundaries += 1
            self._reset_envs()
        if boundary or end:
            self.record(self.statistics())
        metrics, self._metrics = self._metrics, {}
        return metrics

    def _reset_envs(self) -> None:
        from moma.algorithms.sb3_glue import reset_training_envs

        reset_training_envs(self.model, boundary_seed(self.seed, self._boundaries))
        self._reset_at = self.step

    def schedule(self):
        from moma.training.driver import Schedule

        c = self.config
        return Schedule(total=c.steps, eval_every=c.eval_every, eval_episodes=c.eval_episodes,
                        checkpoint_every=c.eval_every, at_start=True, nominal=True)

    def nominal_checkpoints(self) -> bool:
        return True

    def evaluation_policy(self):
        return self.model

    def prepare_checkpoint(self) -> None:
        # Checkpoints on the config's schedule fall on boundaries, whose reset is done. One
        # elsewhere (another checkpoint_every) is a boundary of its own, as resume needs.
        self._off_boundary = self._reset_at != self.step
        if self._off_boundary:
            self._boundaries += 1

    def after_checkpoint(self) -> None:
        if self._off_boundary:
            self._reset_envs()

    def after_resume(self) -> None:
        self._reset_envs()

    @property
    def policy(self):
        import torch

        from moma.algorithms.sb3_glue import to_moma_policy

        # the MomaPolicy's own initial weights are overwritten by the model's: drawing them must not move the
        # generators SB3 trains with, or reading .policy (save() does) would change the updates that follow
        with torch.random.fork_rng(devices=[]):
            return to_moma_policy(self.model, meta={"algorithm": self.name, "env_id": self.env_id, "seed": self.seed})

    def final_metrics(self) -> dict[str, float]:
        return {"env_steps": float(self.step)}

    def state_dict(self) -> dict[str, Any]:
        from moma.algorithms.sb3_glue import model_state

        return {"model": model_state(self.model), "extra": None if self.extra is None else self.extra.state_dict(),
                "boundaries": self._boundaries, "next_boundary": self._next_boundary}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        from moma.algorithms.sb3_glue import load_model_state

        load_model_state(self.model, state["model"])
        self._restored_ep_info = list(state["model"]["ep_info"])
        if self.extra is not None and state.get("extra") is not None:
            self.extra.load_state_dict(state["extra"])
        self._boundaries = int(state["boundaries"])
        # checkpoints from before boundaries lived in learn() fell on the config's boundaries only
        self._next_boundary = int(state.get("next_boundary", self._boundaries * self.config.eval_every))


class OffPolicyLearner(OnlineLearner):
    """SQIL and AdRIL: SAC (or soft Q-learning DQN) whose replay buffer, an
    ``ImitationReplayBuffer``, holds the expert's rows beside the learner's and rewards them all
    with the learner's ``labeler()``, relabelling every ``round_length()`` environment steps
    (None: never). A new imitation reward is a subclass with another ``labeler()``; a buffer of
    another kind, one with another ``buffer_class()``."""

    def labeler(self) -> "Labeler":
        raise NotImplementedError

    def round_length(self) -> int | None:
        return None

    def buffer_class(self) -> type:
        """The replay buffer: ``ImitationReplayBuffer`` or a subclass of it (its own ``__init__``
        arguments from ``buffer_kwargs()``); it may set itself up before its first relabel."""
        from moma.algorithms.replay import ImitationReplayBuffer

        return ImitationReplayBuffer

    def buffer_kwargs(self) -> dict[str, Any]:
        return {}

    def build(self):
        from moma.algorithms.replay import expert_rows
        from moma.algorithms.sb3_glue import make_offpolicy_learner

        rows = expert_rows(self.demos, self.action_space)
        return make_offpolicy_learner(self.env_id, self.config, self.seed, rows, self.labeler(), round_length=self.round_length(),
                                      buffer_class=self.buffer_class(), device=self.device, **self.buffer_kwargs()), None

    def statistics(self) -> dict[str, float]:
        return self.model.replay_buffer.stats()
