"""Stable-Baselines3 models as moma experts, loaded without unpickling.

An SB3 zip holds ``data``, a JSON object, and ``policy.pth``, a state dict. The entries of ``data``
that JSON cannot hold (the policy class, the spaces, schedules) are base64 cloudpickle, with a
readable summary beside them; SB3's ``.load`` unpickles them, so a crafted zip runs its code.
``load_sb3_expert`` reads the readable parts only:

- the policy class, which must be one of SB3's own MLP policies (PPO/A2C's ``ActorCriticPolicy``,
  ``SACPolicy``, ``TD3Policy``, ``DQNPolicy``), named by its module and ``__init__``;
- its keyword arguments (``net_arch``, ``activation_fn`` among torch's activations,
  ``log_std_init``, ``use_sde``, ...); the optimiser's are dropped, an expert does not train;
- the observation and action spaces (Box or Discrete) from their shapes and printed bounds, or the
  environment's when ``env_id`` is given and they agree;

builds that policy with SB3's own class, and loads ``policy.pth`` with ``weights_only=True``. The
expert acts through SB3's ``policy.predict``, as the model ``.load`` returns would (DQN's
epsilon-greedy exploration included). A zip that cannot be read this way (another policy class, a
custom feature extractor, other spaces) loads through SB3's loader only with ``trusted=True``.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np

from moma.errors import DataError
from moma.files import open_regular, open_zip, read_all, read_member, read_weights

ALGOS = ("SAC", "PPO", "DQN", "TD3", "A2C")
_DATA_LIMIT = 64 << 20  # the JSON of a model is kilobytes; more is not an SB3 zip

# What SB3 writes for a class it pickles: "<class 'torch.nn.modules.activation.Tanh'>".
_CLASS = re.compile(r"<class '([\w.]+)'>")
_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus", "Mish", "SELU", "CELU", "Hardtanh", "Identity")
# policy_kwargs moma passes on as they are (JSON values), and those that do not change how it acts
_PLAIN_KWARGS = {"net_arch", "log_std_init", "use_sde", "use_expln", "squash_output", "full_std", "clip_mean",
                 "ortho_init", "n_critics", "share_features_extractor", "normalize_images"}
_DROPPED_KWARGS = {"optimizer_class", "optimizer_kwargs"}
_FLATTEN = "stable_baselines3.common.torch_layers.FlattenExtractor"


class SB3Expert:
    """An SB3 model or policy behind moma's ``Expert`` interface (``act`` calls its ``predict``).

    ``exploration_rate`` reproduces ``DQN.predict`` for a bare DQN policy: with
    ``deterministic=False``, that share of calls acts uniformly at random (drawn from ``rng``)."""

    def __init__(self, model, name: str = "sb3", exploration_rate: float = 0.0):
        self.model = model
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.name = name
        self.exploration_rate = float(exploration_rate)

    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        obs = np.asarray(obs)
        if not deterministic and self.exploration_rate > 0:
            rng = rng or np.random.default_rng()
            if rng.random() < self.exploration_rate:
                single = obs.shape == self.observation_space.shape
                start, n = int(self.action_space.start), int(self.action_space.n)
                return rng.integers(start, start + n, size=() if single else len(obs))
        actions, _ = self.model.predict(obs, deterministic=deterministic)
        return actions

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(observation, state, episode_start, deterministic)

    def __repr__(self) -> str:
        return f"SB3Expert({type(self.model).__name__}, {self.name})"


class _NeedsTrust(DataError):
    """An SB3 zip that moma cannot rebuild without SB3's unpickling loader."""


def load_sb3_expert(path: str | os.PathLike, env_id: str | None = None, trusted: bool = False, device="cpu") -> SB3Expert:
    """An SB3 zip as an expert, without unpickling (see the module docstring). With ``env_id``
    the spaces are checked against the environment's. ``trusted=True`` lets SB3's own loader,
    which unpickles parts of the file, read a zip that moma cannot rebuild. ``device``: where its
    policy acts (``moma.nets.resolve_device``)."""
    from moma.nets import resolve_device

    device = resolve_device(device, "expert loading")
    path = Path(path)
    data, state = _read_sb3_zip(path)
    try:
        return _rebuild(path, data, state, env_id, device)
    except _NeedsTrust as err:
        if not trusted:  # a plain DataError: the CLI prints its class name
            raise DataError(
                f"{err}; SB3's loader would unpickle parts of this file, which can run arbitrary code, so moma "
                "loads it only when you trust the file: pass trusted=True (CLI: --trusted)"
            ) from None
    import stable_baselines3 as sb3

    from moma.files import check_zip_file

    check_zip_file(path, "an SB3 model zip")  # what SB3's load would inflate, within the read budget, before it runs
    model = getattr(sb3, sb3_algo_of(path, data)).load(path, device=device)
    return SB3Expert(model, name=path.name)


def _read_sb3_zip(path: Path) -> tuple[dict, dict]:
    with open_regular(path, kind="expert file") as handle, open_zip(handle, path, "an SB3 model zip") as zf:
        raw = read_member(zf, path, "data", limit=_DATA_LIMIT)
        try:
            data = json.loads(raw)
        except (ValueError, RecursionError) as err:
            raise DataError(f"{path}: member 'data' is not JSON ({str(err)[:80]}); expected an SB3 model zip") from None
        if not isinstance(data, dict):
            raise DataError(f"{path}: member 'data' is not a JSON object; expected an SB3 model zip")
        return data, read_weights(zf, path, "policy.pth")


def sb3_algo_of(path: str | os.PathLike, data: dict | None = None) -> str:
    """The algorithm of an SB3 zip, read from its JSON ``data`` entry (nothing is unpickled)."""
    path = Path(path)
    if data is None:
        data, _ = _read_sb3_zip(path)
    meta = path.with_name("expert.json")  # written by moma's train_expert
    if meta.exists():
        try:
            algo = json.loads(read_all(meta)).get("algo")
        except (ValueError, AttributeError, RecursionError):
            algo = None
        if algo in ALGOS:
            return algo
    entry = data.get("policy_class")
    module = str(entry.get("__module__", "")) if isinstance(entry, dict) else ""
    for algo in ALGOS:
        if f".{algo.lower()}." in module:
            return algo
    # ActorCriticPolicy lives in common.policies: tell the algorithms apart by their own settings
    for key, algo in (("target_entropy", "SAC"), ("exploration_fraction", "DQN"), ("policy_delay", "TD3"), ("n_epochs", "PPO")):
        if key in data:
            return algo
    if "common.policies" in module:
        return "A2C"
    raise DataError(f"{path}: cannot tell which SB3 algorithm wrote this model (policy module {module!r})")


# -- rebuilding the policy from the readable parts ----------------------------------------------


def _rebuild(path: Path, data: dict, state: dict, env_id: str | None, device=None) -> SB3Expert:
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.dqn.policies import DQNPolicy

    cls = _policy_class(path, data)
    observation_space, action_space = _spaces(path, data, env_id)
    kwargs = _policy_kwargs(path, data.get("policy_kwargs", {}))
    if cls is ActorCriticPolicy:
        kwargs.setdefault("use_sde", bool(data.get("use_sde", False)))  # as OnPolicyAlgorithm passes it
    _check_size(path, kwargs.get("net_arch"), observation_space, action_space, state)
    try:
        policy = cls(observation_space, action_space, _no_schedule, **kwargs)
    except (TypeError, ValueError, KeyError, AssertionError) as err:
        raise DataError(f"{path}: cannot build its {cls.__name__} from member 'data' ({err})") from None
    try:
        policy.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).splitlines()[1:2] or [str(err)]
        raise DataError(f"{path}: member 'policy.pth' does not fit the policy member 'data' describes ({first[0].strip()})") from None
    policy.to(torch.device("cpu") if device is None else device)
    policy.set_training_mode(False)
    if kwargs.get("use_sde"):
        policy.reset_noise()  # as SB3's load does for gSDE models
    exploration = data.get("exploration_rate", 0.0) if cls is DQNPolicy else 0.0
    if not isinstance(exploration, (int, float)) or not 0 <= exploration <= 1:
        raise DataError(f"{path}: member 'data': 'exploration_rate' is {exploration!r}, expected a number in [0, 1]")
    return SB3Expert(policy, name=path.name, exploration_rate=exploration)


def _no_schedule(_progress: float) -> float:
    return 0.0  # an expert does not train: its optimiser's learning rate is never used


def _policy_class(path: Path, data: dict):
    import stable_baselines3 as sb3

    known = {(c.__module__, c.__name__): c for c in (getattr(sb3, a).policy_aliases["MlpPolicy"] for a in ALGOS)}
    entry = data.get("policy_class")
    if not isinstance(entry, dict):
        raise _NeedsTrust(f"{path}: member 'data' names no policy class")
    match = re.match(r"<function (\w+)\.__init__ at ", str(entry.get("__init__", "")))
    key = (str(entry.get("__module__", "")), match.group(1) if match else "?")
    if key not in known:
        expected = ", ".join(sorted(name for _, name in known))
        raise _NeedsTrust(f"{path}: its policy class is {key[0]}.{key[1]}, not one of SB3's MLP policies ({expected})")
    return known[key]


def _policy_kwargs(path: Path, entry) -> dict:
    """The policy's keyword arguments: a plain JSON object, or (when one of them is a class) the
    readable summary of a pickled dict, where classes appear as "<class '...'>"."""
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise DataError(f"{path}: member 'data': 'policy_kwargs' is not an object")
    kwargs = {}
    for key, value in entry.items():
        if key in (":type:", ":serialized:") or key in _DROPPED_KWARGS:
            continue
        if key in _PLAIN_KWARGS:
            kwargs[key] = value
        elif key == "activation_fn":
            kwargs[key] = _activation(path, value)
        elif key == "features_extractor_class" and _class_name(value) == _FLATTEN:
            continue  # SB3's default
        elif key == "features_extractor_kwargs" and not value:
            continue
        else:
            raise _NeedsTrust(f"{path}: its policy_kwargs set {key!r} ({str(value)[:60]}), which moma does not rebuild")
    return kwargs


def _class_name(value) -> str | None:
    match = _CLASS.fullmatch(str(value))
    return match.group(1) if match else None


def _activation(path: Path, value):
    from torch import nn

    name = _class_name(value) or ""
    module, _, cls = name.rpartition(".")
    if not module.startswith("torch.nn.modules.") or cls not in _ACTIVATIONS:
        raise _NeedsTrust(f"{path}: its activation_fn is {str(value)[:60]}, not one of torch's activations")
    return getattr(nn, cls)


def _check_size(path: Path, net_arch, observation_space, action_space, state: dict) -> None:
    """Refuse a net_arch the weights cannot fill before building it: one chain of its layers
    never holds more numbers than the whole of ``policy.pth``, whose size the file bounds."""
    from gymnasium.spaces import flatdim

    held = sum(t.numel() for t in state.values())
    arch = net_arch if net_arch is not None else [64, 64]
    chains = list(arch.values()) if isinstance(arch, dict) else [arch]
    n_in, n_out = flatdim(observation_space) + flatdim(action_space), flatdim(action_space)
    for chain in chains:
        if not isinstance(chain, list) or not all(isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in chain):
            raise DataError(f"{path}: member 'data': net_arch {str(arch)[:60]} is not lists of positive integers")
        dims = [n_in, *chain, n_out]
        needed = sum(a * b for a, b in zip(dims, dims[1:]))
        if needed > held + 4096:
            raise DataError(f"{path}: member 'data': net_arch {chain} needs {needed} weights, policy.pth holds {held}")


# -- spaces ---------------------------------------------------------------------------------------

_BOX = "<class 'gymnasium.spaces.box.Box'>"
_DISCRETE = "<class 'gymnasium.spaces.discrete.Discrete'>"
_DTYPES = re.compile(r"(float|int|uint)(8|16|32|64)")


def _spaces(path: Path, data: dict, env_id: str | None):
    """The stored spaces, as SB3's ``.load`` uses them. With ``env_id`` their kind and shape must be
    the environment's, whose exact bounds replace the printed ones (8 decimals) when they agree,
    and stand in for bounds the zip did not print in full."""
    keys = ("observation_space", "action_space")
    stored = [_read_space(path, data.get(key), key) for key in keys]
    if env_id is None:
        for space in stored:
            if isinstance(space, str):
                raise _NeedsTrust(f"{path}: {space}; give the environment (env_id, CLI --env) to take it from there")
        return tuple(stored)
    from moma.envs import env_spaces

    spaces = []
    for space, env_space, key in zip(stored, env_spaces(env_id), keys):
        kind = _BOX if type(env_space).__name__ == "Box" else _DISCRETE
        if data[key].get(":type:") != kind or list(data[key].get("_shape") or []) != list(env_space.shape):
            described = f"{str(data[key].get(':type:'))[8:-2]} of shape {tuple(data[key].get('_shape') or ())}"
            raise DataError(f"{path}: the expert's {key} is {described}, {env_id} has {env_space}")
        spaces.append(env_space if isinstance(space, str) or space == env_space else space)
    return tuple(spaces)


def _read_space(path: Path, entry, key: str):
    """The space, or a string saying why it cannot be read without unpickling."""
    import gymnasium as gym

    if not isinstance(entry, dict):
        raise DataError(f"{path}: member 'data' has no readable {key}")
    kind = entry.get(":type:")
    if kind == _DISCRETE:
        try:
            n, start = int(entry["n"]), int(entry.get("start", 0))
        except (KeyError, TypeError, ValueError):
            return f"its {key} (Discrete) has no readable n"
        if n < 1:
            raise DataError(f"{path}: member 'data': {key} is Discrete({n}), expected n >= 1")
        return gym.spaces.Discrete(n, start=start)
    if kind != _BOX:
        return f"its {key} is {str(kind)[:60]}, which moma reads only as a Box or Discrete"
    shape, dtype = entry.get("_shape"), str(entry.get("dtype"))
    if not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape) or not _DTYPES.fullmatch(dtype):
        raise DataError(f"{path}: member 'data': {key} is a Box without a readable shape and dtype")
    size = math.prod(shape)
    if size > 1 << 20:
        raise DataError(f"{path}: member 'data': {key} is a Box of shape {tuple(shape)}, more than moma's MLP experts read")
    low, high = (_printed_array(entry.get(bound), size) for bound in ("low", "high"))
    if low is None or high is None:
        return f"its {key}'s bounds are not printed in full"
    dtype = np.dtype(dtype)
    return gym.spaces.Box(low.reshape(shape).astype(dtype), high.reshape(shape).astype(dtype), dtype=dtype)


def _printed_array(text, size: int) -> np.ndarray | None:
    """An array from numpy's printed form ("[-4.8 -inf  0.4]"); None when it was elided ('...')."""
    if not isinstance(text, str):
        return None
    tokens = text.replace("[", " ").replace("]", " ").split()
    if len(tokens) != size:
        return None
    try:
        return np.array([float(t) for t in tokens])
    except ValueError:
        return None
