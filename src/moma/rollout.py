"""Running episodes: the engine behind demonstrations, evaluation and interactive rounds.

``run_episodes`` plays ``n_episodes`` episodes, episode k reset with seed ``seed + k``, on
``n_envs`` copies stepped in lockstep so that the policy sees one batch of observations per step.
An episode's seed never depends on how many copies run, so results are the same with 1 or 8
copies. Only copies with an episode in progress are stepped.

The actor is anything with ``act(obs, deterministic=...)`` (moma's experts and policies),
``predict(obs, deterministic=...)`` (SB3 models) or a plain callable, ``obs_batch -> actions`` or
one observation -> one action (``moma.experts.base.batched`` tells which). The env is anything
``moma.envs.as_env_source`` takes: an id, a factory, or an instance (which plays the episodes one
after the other). With
``actor_obs="full_obs"`` the actor reads ``info["full_obs"]`` instead of the observation (an expert
on the truncated LunarLander).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from moma.data.rounds import RoundData
from moma.data.trajectory import Trajectory
from moma.errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from moma.experts.interactive import InteractiveExpert


def as_action_fn(actor: Any, deterministic: bool = True, rng: np.random.Generator | None = None,
                 spaces: tuple | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """A batched ``obs -> actions`` function for any kind of actor. A plain callable may act on a
    batch or on one observation (``moma.experts.base.batched`` tells which, given ``spaces``)."""
    if hasattr(actor, "act"):
        return lambda obs: actor.act(obs, deterministic=deterministic, rng=rng)
    if hasattr(actor, "predict"):
        return lambda obs: actor.predict(obs, deterministic=deterministic)[0]
    if callable(actor):
        from moma.experts.base import batched

        return batched(actor, *(spaces or (None, None)))
    raise ConfigError(f"cannot act with {type(actor).__name__}: expected act(), predict() or a callable")


@dataclass
class Episode:
    trajectory: Trajectory
    full_obs: np.ndarray | None = None  # (T + 1, full_dim) when the env exposes info["full_obs"]
    infos: list[dict] = field(default_factory=list)  # the final step's info is infos[-1]

    @property
    def ret(self) -> float:
        return float(self.trajectory.rewards.sum())


def run_episodes(
    actor: Any,
    env: Any,
    n_episodes: int,
    seed: int = 0,
    n_envs: int | None = None,
    deterministic: bool = True,
    actor_obs: str | None = None,
    rng: np.random.Generator | None = None,
    env_kwargs: dict | None = None,
    keep_infos: bool = False,
    progress: Callable[[int], None] | None = None,
    max_steps: int | None = None,
) -> list[Episode]:
    """Play ``n_episodes`` episodes; return them in seed order with full trajectories.

    ``env``: anything ``moma.envs.as_env_source`` takes (with ``env_kwargs`` for an id). A
    ``gymnasium.Env`` instance plays every episode itself, one after the other, and stays open."""
    from moma.envs import as_env_source

    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
    source = as_env_source(env, **(env_kwargs or {}))
    n_envs = min(n_episodes, n_envs or min(n_episodes, 8)) if source.copies else 1
    envs = [source.make() for _ in range(n_envs)]
    act = as_action_fn(actor, deterministic=deterministic, rng=rng,
                       spaces=(envs[0].observation_space if actor_obs is None else None, envs[0].action_space))
    results: list[Episode | None] = [None] * n_episodes
    # per-copy episode state
    episode_of = [-1] * n_envs
    buffers: list[dict[str, list]] = [{} for _ in range(n_envs)]
    obs_now: list[Any] = [None] * n_envs
    info_now: list[dict] = [{} for _ in range(n_envs)]
    next_episode = 0

    def start(i: int) -> None:
        nonlocal next_episode
        k = next_episode
        next_episode += 1
        obs, info = envs[i].reset(seed=seed + k)
        episode_of[i] = k
        obs_now[i], info_now[i] = obs, info
        buffers[i] = {"obs": [obs], "acts": [], "rewards": [], "full": [info.get("full_obs")], "infos": []}

    for i in range(n_envs):
        start(i)
    try:
        while any(k >= 0 for k in episode_of):
            active = [i for i in range(n_envs) if episode_of[i] >= 0]
            if actor_obs is None:
                batch = np.stack([np.asarray(obs_now[i]) for i in active])
            else:
                batch = np.stack([np.asarray(info_now[i][actor_obs]) for i in active])
            actions = np.asarray(act(batch))
            for j, i in enumerate(active):
                action = actions[j]
                obs, reward, terminated, truncated, info = envs[i].step(action)
                buf = buffers[i]
                buf["acts"].append(action)
                buf["rewards"].append(float(reward))
                buf["obs"].append(obs)
                buf["full"].append(info.get("full_obs"))
                if keep_infos:
                    buf["infos"].append(info)
                obs_now[i], info_now[i] = obs, info
                if max_steps is not None and len(buf["acts"]) >= max_steps and not terminated:
                    truncated = True
                if terminated or truncated:
                    k = episode_of[i]
                    results[k] = _finish(buf, bool(terminated), bool(truncated), seed + k, info, keep_infos)
                    if progress is not None:
                        progress(1)
                    if next_episode < n_episodes:
                        start(i)
                    else:
                        episode_of[i] = -1
    finally:
        for env in envs:
            env.close()
    return results  # type: ignore[return-value]


def _finish(buf: dict, terminated: bool, truncated: bool, seed: int, info: dict, keep_infos: bool) -> Episode:
    rewards = np.asarray(buf["rewards"], dtype=np.float64)
    acts = np.asarray(buf["acts"])
    traj = Trajectory(
        obs=np.asarray(buf["obs"]),
        acts=acts,
        rewards=rewards,
        terminated=terminated,
        truncated=truncated and not terminated,
        meta={"seed": seed, "return": float(rewards.sum()), "length": len(acts)},
    )
    full = None if buf["full"][0] is None else np.asarray(buf["full"])
    infos = buf["infos"] if keep_infos else [info]
    return Episode(traj, full, infos)


# -- interactive rounds ---------------------------------------------------------------------------

def learner_view(env: Any) -> Callable[[np.ndarray], np.ndarray]:
    """Maps a batch of full states to what the learner sees (TruncateObservation: the first dims)."""
    from moma.envs import make_env

    made = make_env(env)
    try:
        keep = made.get_wrapper_attr("keep")
    except AttributeError:
        raise ConfigError(f"{env}: a beta mixture with an expert that reads the full state needs a "
                          "TruncateObservation environment") from None
    finally:
        made.close()
    return lambda full: np.asarray(full)[..., :keep]


def collect_round(
    learner: Any,
    expert: InteractiveExpert,
    env: Any,
    n_episodes: int,
    round_index: int,
    seed: int,
    beta: float = 0.0,
    rng: np.random.Generator | None = None,
    progress: Callable[[int], None] | None = None,
) -> RoundData:
    """Play ``n_episodes`` (episode k seeded ``seed + k``) and label every visited state.

    beta: at each step the expert's action is executed with probability beta, the learner's
    otherwise (1: an expert rollout, where the executed actions are the labels; ``learner`` may
    then be None). The learner's actions at the visited states are recorded when it exists.

    Every answer of the expert is checked against the action space before it is executed or
    stored (``moma.experts.interactive.check_labels``): a wrong count, shape or dtype, or a
    discrete label that is not an action, is refused naming the round and the state; a Box label
    outside the bounds is clipped, and ``RoundData.clipped_labels`` counts them.
    """
    from moma.envs import as_env_source
    from moma.experts.interactive import check_labels

    if not 0.0 <= beta <= 1.0:
        raise ConfigError(f"beta must lie in [0, 1], got {beta}")
    if learner is None and beta < 1.0:
        raise ConfigError("a round with beta < 1 needs a learner")
    rng = rng if rng is not None else np.random.default_rng(seed)
    source = as_env_source(env)
    action_space = source.spaces()[1]
    reads = expert.reads
    clipped = 0

    def ask(states: np.ndarray, where: str) -> np.ndarray:
        nonlocal clipped
        labels, n_clipped = check_labels(expert.label(states, rng), action_space, len(states), where)
        clipped += n_clipped
        return labels

    during = f"round {round_index} (a label asked during the rollout)"
    if beta >= 1.0:
        actor, actor_obs = (lambda obs: ask(obs, during)), reads
    elif beta <= 0.0:
        actor, actor_obs = as_action_fn(learner), None
    else:
        view = learner_view(source) if reads is not None else (lambda x: x)
        learner_act = as_action_fn(learner)

        def actor(obs):
            a_learner = np.asarray(learner_act(view(obs)))
            a_expert = ask(obs, during).reshape(a_learner.shape).astype(a_learner.dtype)
            pick = rng.random(len(obs)) < beta
            return np.where(pick.reshape((-1,) + (1,) * (a_learner.ndim - 1)), a_expert, a_learner)

        actor_obs = reads
    episodes = run_episodes(actor, source, n_episodes, seed=seed, actor_obs=actor_obs, progress=progress)
    obs = np.concatenate([e.trajectory.obs[: len(e.trajectory.acts)] for e in episodes])
    executed = np.concatenate([e.trajectory.acts for e in episodes])
    full = None
    if episodes[0].full_obs is not None:
        full = np.concatenate([e.full_obs[: len(e.trajectory.acts)] for e in episodes])
    if reads is not None and full is None:
        raise ConfigError(f"the expert reads info[{reads!r}] but {source} does not provide it")
    expert_in = full if reads is not None else obs
    if beta >= 1.0:
        labels = executed  # the expert's own rollouts: its executed actions are the labels
    else:
        clipped = 0  # what is stored: the labels of the visited states
        labels = ask(expert_in, f"round {round_index}").reshape(executed.shape).astype(executed.dtype)
    learner_actions = None if learner is None else np.asarray(as_action_fn(learner)(obs)).reshape(executed.shape)
    return RoundData(
        obs=obs.astype(np.float32),
        full_obs=None if full is None else full.astype(np.float32),
        learner_actions=learner_actions,
        expert_actions=labels,
        round=round_index,
        returns=np.array([e.ret for e in episodes]),
        beta=float(beta),
        clipped_labels=clipped,
    )
