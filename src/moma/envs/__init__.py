"""Environments: what ``env=`` accepts (``EnvSource``), the registry, make_env / make_vec_env, wrappers,
forest navigation."""

from moma.envs.registry import (ENVS, EnvInfo, EnvSource, as_env_source, env_info, env_spaces, make_env, make_vec_env,
                                register_moma_envs)
from moma.envs.wrappers import TruncateObservation

__all__ = [
    "ENVS",
    "EnvInfo",
    "EnvSource",
    "TruncateObservation",
    "as_env_source",
    "env_info",
    "env_spaces",
    "make_env",
    "make_vec_env",
    "register_moma_envs",
]
