"""The interactive expert: anything that labels a batch of states with the expert's actions, as
DAgger and DAeQuIL ask it to. The expert may read more than the learner: on the truncated
LunarLander the learner sees 6 dims and the paper's expert 8 (``info["full_obs"]``)."""

from __future__ import annotations

import typing
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym

import numpy as np

from moma.errors import ConfigError, DataError

@runtime_checkable
class InteractiveExpert(Protocol):
    """Anything that labels a batch of states with the expert's actions.

    reads: which observation the expert takes: None for the learner's own, ``"full_obs"`` for
    ``info["full_obs"]`` (an expert that sees the full state while the learner sees part of it).
    label(obs, rng): obs (n, *expert_obs_shape) -> actions (n, *action_shape) (discrete: (n,)
    integers). A stochastic expert draws from ``rng``.
    """

    reads: str | None

    def label(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray: ...


class ExpertLabeler:
    """An ``InteractiveExpert`` (and an actor for rollouts) around any expert.

    Accepts moma's ``Expert`` (``act``: the paper's zips, moma policies, the forest demonstrator),
    SB3 models (``predict``) and plain callables ``obs_batch -> actions``. ``deterministic`` is
    passed on to experts that take it (the paper's experts act greedily, as in their demos).
    """

    def __init__(self, expert: Any, reads: str | None = None, deterministic: bool = True, name: str | None = None):
        if not (hasattr(expert, "act") or hasattr(expert, "predict") or callable(expert)):
            raise ConfigError(f"cannot ask {type(expert).__name__} for labels: expected act(), predict() or a callable")
        self.expert, self.reads, self.deterministic = expert, reads, deterministic
        self.name = name or type(expert).__name__
        self._batched = None  # a plain callable, batched or per observation (moma.experts.base.batched)

    def label(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        obs = np.asarray(obs)
        if hasattr(self.expert, "act"):
            return np.asarray(self.expert.act(obs, deterministic=self.deterministic, rng=rng))
        if hasattr(self.expert, "predict"):
            return np.asarray(self.expert.predict(obs, deterministic=self.deterministic)[0])
        if self._batched is None:
            from moma.experts.base import batched

            self._batched = batched(self.expert)
        return np.asarray(self._batched(obs))

    def __repr__(self) -> str:
        return f"ExpertLabeler({self.name}, reads={self.reads!r})"


def as_interactive_expert(expert: Any, env_id: str | None = None, reads: str | None | typing.Literal["auto"] = "auto") -> InteractiveExpert:
    """``expert`` as an ``InteractiveExpert``.

    ``reads="auto"``: the full state (``info["full_obs"]``) when the environment hides part of it
    from the learner (``env_info(env_id).expert_obs``) and the expert's observation space is not
    the learner's; otherwise the learner's observation.
    """
    if isinstance(expert, InteractiveExpert) and not isinstance(expert, ExpertLabeler) and reads == "auto":
        return expert
    if isinstance(expert, ExpertLabeler):
        return expert if reads == "auto" else ExpertLabeler(expert.expert, reads, expert.deterministic, expert.name)
    if reads == "auto":
        from moma.envs.registry import expert_reads

        reads = None if env_id is None else expert_reads(env_id, expert)
    return ExpertLabeler(expert, reads=reads)


def resolve_expert(spec: str, env_id: str) -> InteractiveExpert:
    """The expert named by a config: ``"auto"`` (the forest's demonstrator on moma/Forest-v0, the
    paper's expert elsewhere), ``"paper"``, ``"forest"`` or a path (``moma.experts.load_expert``)."""
    from moma.experts import load_expert

    if spec == "auto":
        spec = "forest" if env_id == "moma/Forest-v0" else "paper"
    return as_interactive_expert(load_expert(spec, env_id), env_id)


def check_labels(labels: Any, action_space: gym.Space, n: int, where: str) -> tuple[np.ndarray, int]:
    """An expert's answer for ``n`` states, checked against ``action_space`` before it is used or
    stored; returns (labels of shape (n, *action_shape), how many labels were clipped).

    Refused with a ``DataError`` naming ``where`` (the round) and the state's index: another
    count, another shape, a non-numeric dtype; for a ``Discrete`` space a label that is not an
    integer (0.7 is refused, never truncated) or lies outside the space. A ``Box`` label outside
    the bounds is clipped to them, as SB3 clips the actions it sends to an env, and counted; one
    that is not finite is refused.
    """
    try:
        labels = np.asarray(labels)
    except (TypeError, ValueError) as err:
        raise DataError(f"{where}: the expert's labels are not an array ({err})") from None
    if labels.ndim == 0 or len(labels) != n:
        got = "one label" if labels.ndim == 0 else f"{len(labels)} labels"
        raise DataError(f"{where}: the expert gave {got} for {n} states (one label per state: an expert labels a batch)")
    if not (np.issubdtype(labels.dtype, np.number) or labels.dtype == np.bool_):
        raise DataError(f"{where}: the expert's labels have dtype {labels.dtype}, expected numbers for {action_space}")
    if isinstance(action_space, gym.spaces.Discrete):
        if labels.shape not in ((n,), (n, 1)):
            raise DataError(f"{where}: the expert's labels have shape {labels.shape}, expected ({n},) for {action_space}")
        labels = labels.reshape(n)
        if not np.issubdtype(labels.dtype, np.integer):
            values = labels.astype(np.float64)
            bad = np.flatnonzero(~np.isfinite(values) | (values != np.round(values)))
            if len(bad):
                raise DataError(f"{where}, state {bad[0]}: the expert's label {labels[bad[0]].item()!r} is not an integer, "
                                f"as an action of {action_space} must be (it is refused, not truncated)")
            labels = values.astype(np.int64)
        start, size = int(action_space.start), int(action_space.n)
        bad = np.flatnonzero((labels < start) | (labels >= start + size))
        if len(bad):
            raise DataError(f"{where}, state {bad[0]}: the expert's label {labels[bad[0]]} is not an action of {action_space} "
                            f"({len(bad)} of {n} labels out of range)")
        return labels, 0
    if isinstance(action_space, gym.spaces.Box):
        shape = tuple(action_space.shape)
        size = int(np.prod(shape)) if shape else 1
        if labels.shape[1:] != shape and labels[0].size != size:
            raise DataError(f"{where}: the expert's labels have shape {labels.shape}, expected ({n}, {', '.join(map(str, shape))}) "
                            f"for {action_space}")
        labels = labels.reshape((n, *shape))
        finite = np.isfinite(labels.reshape(n, -1)).all(1)
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            raise DataError(f"{where}, state {i}: the expert's label {labels[i].tolist()} is not finite")
        low, high = action_space.low, action_space.high
        outside = ((labels < low) | (labels > high)).reshape(n, -1).any(1)
        if outside.any():
            labels = np.clip(labels, low, high).astype(labels.dtype, copy=False)
        return labels, int(outside.sum())
    return labels, 0
