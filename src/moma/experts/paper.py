"""The experts released with the paper (Stable-Baselines3 0.10 zips from 2021).

Their pickled ``data`` entry refers to the old ``gym`` package, so today's ``SAC.load`` fails on
them; the weights load as a plain state dict from the ``policy.pth`` member (``weights_only=True``,
no pickle: ``moma.files.read_weights``, which ``moma.experts.sb3`` uses for today's zips too). They become ``MomaPolicy`` objects with the same arithmetic:

- SAC (gSDE): ``actor.latent_pi.{0,2}`` ReLU, ``actor.mu.0``; action = tanh(clamp(mu, -2, 2)).
- PPO, discrete: ``mlp_extractor.{shared_net,policy_net}.{0,2}`` tanh, ``action_net``; argmax.
- PPO, continuous (Pendulum): the same body; action = the Gaussian mean, clipped to the bounds.
"""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from moma.errors import DataError
from moma.files import open_regular, open_zip, read_member, read_weights
from moma.policies import MomaPolicy

_ZIP = "an SB3 model zip with a policy.pth member"


def read_sb3_version(path: str | os.PathLike) -> str | None:
    """The SB3 version that wrote a model zip (None for the 2021 zips that carry none)."""
    with open_regular(path, kind="expert file") as handle, open_zip(handle, path, _ZIP) as zf:
        if "_stable_baselines3_version" not in zf.namelist():
            return None
        return read_member(zf, path, "_stable_baselines3_version", limit=256).decode("utf-8", "replace").strip()


def load_paper_expert(path: str | os.PathLike, env_id: str | None = None) -> MomaPolicy:
    """A paper expert zip as a deterministic ``MomaPolicy``. With ``env_id`` the spaces are the
    environment's (and checked against the weights); without it they are inferred."""
    path = Path(path)
    with open_regular(path, kind="expert file") as handle, open_zip(handle, path, _ZIP) as zf:
        state = read_weights(zf, path, "policy.pth")

    if "actor.mu.0.weight" in state:
        layers = ["actor.latent_pi.0", "actor.latent_pi.2", "actor.mu.0"]
        activation, squash, kind = "relu", "clamp_tanh", "sac"
    else:
        body = "mlp_extractor.shared_net" if "mlp_extractor.shared_net.0.weight" in state else "mlp_extractor.policy_net"
        layers = [f"{body}.0", f"{body}.2", "action_net"]
        activation, squash, kind = "tanh", "none", "ppo"
    missing = [f"{name}.weight" for name in layers if f"{name}.weight" not in state]
    if missing:
        raise DataError(f"{path}: policy.pth lacks {missing}; expected a SAC or PPO MLP policy")
    obs_dim = state[f"{layers[0]}.weight"].shape[1]
    out_dim = state[f"{layers[-1]}.weight"].shape[0]
    hidden = tuple(state[f"{name}.weight"].shape[0] for name in layers[:-1])
    discrete = kind == "ppo" and "log_std" not in state

    if env_id is not None:
        from moma.envs import env_spaces

        observation_space, action_space = env_spaces(env_id)
        if getattr(observation_space, "shape", None) != (obs_dim,):
            raise DataError(
                f"{path}: the expert reads observations of size {obs_dim}, {env_id} gives "
                f"{observation_space.shape} (for a truncated environment, load the expert on the full one)"
            )
    else:
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Discrete(out_dim) if discrete else gym.spaces.Box(-1.0, 1.0, (out_dim,), np.float32)
    policy = MomaPolicy(
        observation_space,
        action_space,
        hidden=hidden,
        activation=activation,
        squash=squash,
        rescale_actions=False,  # SAC acts in [-1, 1] = the Bullet bounds; PPO's mean is already in env units
        meta={"source": str(path), "kind": f"paper-{kind}", "env_id": env_id},
    )
    with torch.no_grad():
        for module_index, name in zip([0, 2, 4], layers):
            policy.net[module_index].weight.copy_(state[f"{name}.weight"])
            policy.net[module_index].bias.copy_(state[f"{name}.bias"])
    policy.eval()
    return policy

