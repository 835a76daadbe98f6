"""The environments moma knows, and how to make them.

``make_env(env_id, seed=...)`` builds one environment; ``make_vec_env`` builds vectorised copies for
rollouts and evaluation. Any Gymnasium id works; the registry below adds what moma knows about the
paper's environments: the expert's reference return, the folder of the paper's released experts,
and the expert preset used to train one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from moma.errors import ConfigError


@dataclass(frozen=True)
class EnvInfo:
    env_id: str
    description: str
    family: str  # "pybullet", "box2d", "classic", "moma"
    expert_return: float | None = None  # the paper's expert (NOTES.md, paper-experts README)
    paper_folder: str | None = None  # folder in ../shared/data/paper-experts
    paper_expert_file: str | None = None
    preset: str | None = None  # moma.experts.presets name
    in_paper: bool = False
    expert_obs: str | None = None  # info key the expert reads instead of the observation


ENVS: dict[str, EnvInfo] = {
    info.env_id: info
    for info in [
        EnvInfo("HalfCheetahBulletEnv-v0", "PyBullet half cheetah (obs 26, act 6)", "pybullet", 2154.0,
                "HalfCheetahBulletEnv-v0", "halfcheetah_expert.zip", "sac-bullet", True),
        EnvInfo("AntBulletEnv-v0", "PyBullet ant (obs 28, act 8)", "pybullet", 2585.0,
                "AntBulletEnv-v0", "ant_expert.zip", "sac-bullet", True),
        EnvInfo("HopperBulletEnv-v0", "PyBullet hopper (obs 15, act 3)", "pybullet", 2375.0,
                "HopperBulletEnv-v0", "hopper_expert.zip", "sac-bullet"),
        EnvInfo("Walker2DBulletEnv-v0", "PyBullet walker (obs 22, act 6)", "pybullet", 2274.0,
                "Walker2DBulletEnv-v0", "walker_expert.zip", "sac-bullet"),
        EnvInfo("LunarLander-v3", "Box2D lunar lander, discrete (obs 8, 4 actions)", "box2d", 282.0,
                "LunarLander-v2", "lunarlander_expert.zip", "ppo-lunarlander", True),
        EnvInfo("moma/LunarLanderTruncated-v3", "LunarLander-v3, learner sees 6 dims (legs hidden); "
                "info['full_obs'] has all 8", "box2d", 282.0, "LunarLander-v2", "lunarlander_expert.zip",
                "ppo-lunarlander", True, "full_obs"),
        EnvInfo("moma/Forest-v0", "forest navigation (Appendix D): heading in [0, pi] through 100 trees",
                "moma", 65.0, None, None, None, True),
        EnvInfo("CartPole-v1", "classic cart-pole, discrete (fast tests, demo)", "classic", 500.0,
                "CartPole-v1", "cartpole_expert.zip", "ppo-cartpole"),
        EnvInfo("Pendulum-v1", "classic pendulum swing-up, continuous (fast tests, demo)", "classic", -149.0,
                "Pendulum-v0", "pendulum_expert.zip", "sac-pendulum"),
    ]
}


def _make_truncated_lunar(**kwargs) -> gym.Env:
    from moma.envs.wrappers import TruncateObservation

    return TruncateObservation(gym.make("LunarLander-v3", **kwargs), keep=6)


def _make_forest(**kwargs) -> gym.Env:
    from moma.envs.forest import ForestEnv

    return ForestEnv(**kwargs)


@functools.cache
def register_moma_envs() -> None:
    """Register moma's own ids with Gymnasium and import the PyBullet ids (idempotent)."""
    gym.register("moma/LunarLanderTruncated-v3", entry_point=_make_truncated_lunar, max_episode_steps=1000)
    gym.register("moma/Forest-v0", entry_point=_make_forest, max_episode_steps=200)
    try:
        import pybullet_envs_gymnasium  # noqa: F401  (registers the *BulletEnv-v0 ids)
    except ImportError:  # pragma: no cover - a dependency, but keep other envs usable without it
        pass


def env_info(env_id: str) -> EnvInfo | None:
    return ENVS.get(env_id)


def make_env(env, seed: int | None = None, **kwargs) -> gym.Env:
    """Make one environment from an id (``gymnasium.make(env, **kwargs)``) or anything
    ``moma.envs.as_env_source`` takes (a factory's new copy, an instance lent as is); with
    ``seed``, reset it once with that seed so its spaces are seeded too."""
    register_moma_envs()
    if type(env) is not str:
        from moma.envs.source import as_env_source

        made = as_env_source(env, **kwargs).make()
    else:
        try:
            made = gym.make(env, **kwargs)
        except gym.error.Error as err:
            known = ", ".join(ENVS)
            raise ConfigError(f"cannot make environment {env!r}: {err}. moma's environments: {known}") from None
    if seed is not None:
        made.reset(seed=seed)
        made.action_space.seed(seed)
    return made


def make_vec_env(env, n_envs: int, seed: int | None = None, **kwargs) -> gym.vector.SyncVectorEnv:
    """``n_envs`` copies in a SyncVectorEnv with autoreset disabled (callers reset finished copies
    with the seeds they choose, so an episode's seed never depends on how many copies run).
    ``env``: an id (with ``kwargs``), a factory, or an instance when ``n_envs`` is 1."""
    from moma.envs.source import as_env_source

    register_moma_envs()
    if n_envs < 1:
        raise ConfigError(f"n_envs must be at least 1, got {n_envs}")
    source = as_env_source(env, **kwargs)
    if n_envs > 1:
        source.need_copies("a vector env", f"{n_envs} copies")
    make_env(source).close()  # fail early with a clear error on a bad id
    vec = gym.vector.SyncVectorEnv([source.make for _ in range(n_envs)], autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    if seed is not None:
        vec.action_space.seed(seed)
    return vec


def env_spaces(env) -> tuple[gym.Space, gym.Space]:
    """The observation and action spaces of an environment (an id's: made once, then cached)."""
    if type(env) is not str:
        from moma.envs.source import as_env_source

        return as_env_source(env).spaces()
    return _id_spaces(env)


@functools.cache
def _id_spaces(env_id: str) -> tuple[gym.Space, gym.Space]:
    env = make_env(env_id)
    spaces = (env.observation_space, env.action_space)
    env.close()
    return spaces


def expert_reads(env_id: str, expert) -> str | None:
    """The info key an expert must read instead of the observation, or None.

    On an environment that hides part of the state from the learner (``EnvInfo.expert_obs``, the
    truncated lander), an expert whose observation space is not the learner's (the paper's
    8-dimensional expert) reads ``info["full_obs"]``; a policy trained on the learner's view does not.
    """
    info = ENVS.get(env_id)
    if info is None or info.expert_obs is None:
        return None
    space = getattr(expert, "observation_space", None)
    if space is not None and tuple(space.shape) == tuple(env_spaces(env_id)[0].shape):
        return None
    return info.expert_obs


def paper_expert_path(env_id: str, root=None):
    """Where the paper's released expert for ``env_id`` lies under ``root`` (None when unknown)."""
    from moma.paths import paper_experts_dir

    info = ENVS.get(env_id)
    root = paper_experts_dir() if root is None else root
    if info is None or info.paper_folder is None or root is None:
        return None
    return root / info.paper_folder / info.paper_expert_file


def paper_demos_path(env_id: str, root=None):
    from moma.paths import paper_experts_dir

    info = ENVS.get(env_id)
    root = paper_experts_dir() if root is None else root
    if info is None or info.paper_folder is None or root is None:
        return None
    return root / info.paper_folder / "demos.npz"


def observation_dim(space: gym.Space) -> int:
    if isinstance(space, gym.spaces.Discrete):
        return 1
    return int(np.prod(space.shape))
