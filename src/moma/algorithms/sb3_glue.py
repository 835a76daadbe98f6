"""Stable-Baselines3 glue of the online learners: the learners they build, their policies as
``MomaPolicy``, their state for exact checkpoints, their metrics, and the callbacks of
``OnlineLearner.learn``.

SB3's ``train()`` is never copied or overridden (STYLE.md, 4): moma builds SAC, DQN (soft
Q-learning, with a Boltzmann policy) or PPO with its own replay buffer or env wrapper, and
captures everything that decides later updates (modules, optimisers, SAC's entropy coefficient,
the counters, the replay buffer, the random states) for resume.
"""

from __future__ import annotations

import random
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from moma.algorithms.replay import ExpertRows, ImitationReplayBuffer, Labeler
from moma.errors import ConfigError
from moma.logging import PREFIXES
from moma.seeding import restart_seed

# Counters of SB3 algorithms that decide later updates (learning-rate progress, DQN's target
# updates and exploration); saved and restored by name where the algorithm has them.
_COUNTERS = ("num_timesteps", "_episode_num", "_n_updates", "_n_calls", "exploration_rate", "_current_progress_remaining", "learning_starts")


class LinearSchedule:
    """SB3 learning-rate schedule, linear in the model's environment steps t:
    ``initial * (1 - t / horizon)``, 0 from ``horizon`` on; with ``period``, restarting every
    ``period`` steps as when SB3's ``learn(period)`` is called again and again:
    ``initial * (1 - (t mod period) / period)``.

    t is the bound model's ``num_timesteps`` (``bind``), not SB3's ``progress_remaining``, which
    runs over one ``learn()`` call: so ``learn(a)`` then ``learn(b)`` follows the rate of
    ``learn(a + b)``. Unbound (while SB3 builds its optimisers) t is 0.
    """

    def __init__(self, initial: float, horizon: int, period: int | None = None):
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"a LinearSchedule needs a horizon of at least 1 step, got {horizon!r}")
        if period is not None and period < 1:
            raise ValueError(f"a restarting LinearSchedule needs period >= 1, got {period!r}")
        self.initial, self.horizon, self.period = float(initial), horizon, period
        self._clock: Callable[[], int] | None = None

    def bind(self, clock: Callable[[], int]) -> "LinearSchedule":
        """Read t from ``clock()`` (the model's ``num_timesteps``) from now on."""
        self._clock = clock
        return self

    def __call__(self, progress_remaining: float) -> float:
        t = 0 if self._clock is None else int(self._clock())
        if self.period is None:
            # SB3's own arithmetic for progress_remaining, over the run's horizon
            return self.initial * max(1.0 - float(t) / float(self.horizon), 0.0)
        return self.initial * (1.0 - (t % self.period) / self.period)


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


def make_offpolicy_learner(env_id: str, cfg: Any, seed: int, expert: ExpertRows, labeler: Labeler, *, round_length: int | None = None,
                           buffer_class: type = ImitationReplayBuffer, n_envs: int = 1, device: Any = "cpu",
                           **buffer_kwargs: Any):
    """SAC (Box actions) or soft Q-learning DQN (Discrete) on a DummyVecEnv, as ``cfg`` (an
    ``OffPolicyConfig``) sets them, whose replay buffer is ``buffer_class(expert=expert,
    labeler=labeler, ...)``: ``ImitationReplayBuffer`` or a subclass of it (``buffer_kwargs``: the
    subclass's own arguments), sampling as ``cfg`` says, relabelled every ``round_length`` steps.
    A new imitation reward is a new ``labeler``. The linear learning rate runs over
    ``cfg.steps`` (or restarts every ``cfg.restart_every``) of the model's steps. ``device``: a resolved ``torch.device`` (``moma.nets.resolve_device``)."""
    from stable_baselines3 import DQN, SAC

    if not (isinstance(buffer_class, type) and issubclass(buffer_class, ImitationReplayBuffer)):
        raise ConfigError(f"buffer_class must be ImitationReplayBuffer or a subclass of it (its state is checkpointed), got {buffer_class!r}")
    env = make_sb3_vec_env(env_id, n_envs)
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    buffer_kwargs = dict(buffer_kwargs, expert=expert, labeler=labeler, sampling=cfg.sampling, expert_fraction=cfg.expert_fraction,
                         round_length=round_length)
    kwargs = dict(replay_buffer_class=buffer_class, replay_buffer_kwargs=dict(buffer_kwargs, seed=seed), seed=seed, device=device, verbose=0)

    def schedule(initial: float):
        return LinearSchedule(initial, cfg.steps, cfg.restart_every) if cfg.lr_schedule == "linear" else initial

    if discrete:
        lr = schedule(cfg.dqn_lr)
        model = DQN(
            boltzmann_dqn_policy(cfg.temperature), env, learning_rate=lr, buffer_size=cfg.buffer_size,
            learning_starts=cfg.dqn_learning_starts, batch_size=cfg.dqn_batch_size, gamma=cfg.dqn_gamma,
            train_freq=cfg.dqn_train_freq, target_update_interval=cfg.dqn_target_update_interval,
            exploration_initial_eps=0.0, exploration_final_eps=0.0,
            policy_kwargs=dict(net_arch=list(cfg.hidden_discrete)), **kwargs,
        )
    else:
        lr = schedule(cfg.lr)
        model = SAC(
            "MlpPolicy", env, learning_rate=lr, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
            batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=cfg.train_freq,
            gradient_steps=cfg.gradient_steps, ent_coef=cfg.ent_coef,
            policy_kwargs=dict(net_arch=list(cfg.hidden)), **kwargs,
        )
    if isinstance(lr, LinearSchedule):
        lr.bind(lambda: model.num_timesteps)
    return model


def make_sb3_vec_env(env_id: str, n_envs: int = 1):
    """SB3's DummyVecEnv of moma environments, each in SB3's Monitor (episode statistics)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from moma.envs import as_env_source, make_env

    as_env_source(env_id).need_copies("an online learner", "it keeps its training envs open while it evaluates on others")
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


# -- metrics -------------------------------------------------------------------------------------


def metric_key(key: str) -> str:
    """An SB3 record's key as a point's metric key: ``train/x`` becomes bare ``x`` (bare keys mean
    train/), ``rollout/`` and ``time/`` keys stay as they are, any other ``a/b`` becomes ``a_b``."""
    head, sep, rest = key.partition("/")
    if not sep:
        return key
    if head == "train" and "/" not in rest:
        return rest
    return key if head in PREFIXES else key.replace("/", "_")


def collecting_logger(sink: Callable[[dict[str, float]], None]):
    """An SB3 ``Logger`` that hands each dump to ``sink`` as metrics: the numbers only (strings and
    videos are left out), keys as ``metric_key`` gives them. Nothing is written anywhere."""
    from stable_baselines3.common.logger import KVWriter, Logger

    class _Collect(KVWriter):
        def write(self, key_values, key_excluded, step=0):
            sink({metric_key(k): float(v) for k, v in key_values.items()
                  if isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_))})

        def close(self):
            pass

    return Logger(folder=None, output_formats=[_Collect()])


# -- the training loop ---------------------------------------------------------------------------


class PointCallback(BaseCallback):
    """The SB3 side of ``OnlineLearner.learn``: a point at the start of every rollout (after SB3's
    updates) with the learner's ``at_point`` (its boundary, its metrics since the last point),
    progress at every step, the buffer's statistics and SAC's diagnostics at the end of each
    round (recorded for the next point), and the learner's ``after_rollout`` (GAIL's discriminator)."""

    def __init__(self, learner: Any, callbacks, advance):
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
        metrics = self.learner.at_point()
        if self.callbacks.on_point(self.learner, self.model.num_timesteps, metrics):
            self.stop = True

    def _on_step(self) -> bool:
        self.advance(self.training_env.num_envs)
        buffer = getattr(self.model, "replay_buffer", None)
        if isinstance(buffer, ImitationReplayBuffer) and buffer.current_round != self._logged_round:
            self._logged_round = buffer.current_round  # the round just ended (AdRIL's relabels)
            self.learner.record({**buffer.stats(), **sac_diagnostics(self.model, buffer)})
        return not self.stop

    def _on_rollout_end(self) -> None:
        self.learner.after_rollout()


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


class RewardWrapper(VecEnvWrapper):
    """Replaces the reward of each step with ``reward(obs, actions)`` of the (s, a) just taken
    ((n_envs,) float32), and keeps the pairs of the current rollout (``take_pairs``) for whatever
    learns the reward (GAIL's discriminator). The env's own reward goes to each step's info as
    ``env_reward``, for diagnostics only."""

    def __init__(self, venv, reward: Callable[[np.ndarray, np.ndarray], np.ndarray]):
        super().__init__(venv)
        self.reward = reward
        self._obs = None
        self._actions = None
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions):
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self):
        new_obs, env_rewards, dones, infos = self.venv.step_wait()
        obs, acts = self._obs, self._actions
        rewards = self.reward(obs, acts)
        for info, r in zip(infos, env_rewards):
            info["env_reward"] = float(r)
        self.pairs.append((np.array(obs, copy=True), np.array(acts, copy=True)))
        # after an episode ends the VecEnv has reset that copy: new_obs is the next episode's s_0
        self._obs = new_obs
        return new_obs, rewards, dones, infos

    def take_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The rollout's (obs, actions), stacked over steps and env copies; forgets them."""
        obs = np.concatenate([o for o, _ in self.pairs])
        acts = np.concatenate([a for _, a in self.pairs])
        self.pairs = []
        return obs, acts


def reset_training_envs(model, seed: int) -> None:
    env = model.get_env()
    env.seed(seed)
    model._last_obs = env.reset()
    model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)


def sac_diagnostics(model, buffer: ImitationReplayBuffer, n: int = 256) -> dict[str, float]:
    """What tells a SAC imitation learner that works from one that does not: the critic's values on
    the first ``n`` expert rows and on the ``n`` newest learner rows, the entropy coefficient, and
    the deterministic policy's actions at the expert's states (their size, their distance to the
    expert's). Forward passes only, on fixed rows: no random number is drawn, so logging these
    changes no later update. Empty for learners other than SAC."""
    if not (hasattr(model, "critic") and hasattr(model, "actor")) or buffer.n_learner == 0:
        return {}
    m = min(n, len(buffer.expert))
    e_obs = torch.as_tensor(buffer.expert.obs[:m], device=model.device)
    e_act = torch.as_tensor(buffer.expert.acts[:m], device=model.device)
    size = buffer.buffer_size if buffer.full else buffer.pos
    idx = (np.arange(buffer.pos - min(n, size), buffer.pos) % buffer.buffer_size)
    l_obs = torch.as_tensor(buffer.observations[idx, 0], device=model.device)
    l_act = torch.as_tensor(buffer.actions[idx, 0], device=model.device)
    with torch.no_grad():
        q_e = torch.min(torch.cat(model.critic(e_obs, e_act), dim=1), dim=1).values
        q_l = torch.min(torch.cat(model.critic(l_obs, l_act), dim=1), dim=1).values
        pi_e = model.actor(e_obs, deterministic=True)
    out = {"q_expert": float(q_e.mean()), "q_learner": float(q_l.mean()),
           "pi_action_abs": float(pi_e.abs().mean()), "pi_expert_mse": float(((pi_e - e_act) ** 2).mean())}
    log_ent = getattr(model, "log_ent_coef", None)
    if log_ent is not None:
        out["ent_coef"] = float(torch.exp(log_ent.detach()).mean())
    return out
