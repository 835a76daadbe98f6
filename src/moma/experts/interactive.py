"""The interactive expert: anything that labels a batch of states with the expert's actions, as
DAgger and DAeQuIL ask it to. The expert may read more than the learner: on the truncated
LunarLander the learner sees 6 dims and the paper's expert 8 (``info["full_obs"]``)."""

from __future__ import annotations

import typing
from typing import Any, Protocol, runtime_checkable

import numpy as np

from moma.errors import ConfigError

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

    def label(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        obs = np.asarray(obs)
        if hasattr(self.expert, "act"):
            return np.asarray(self.expert.act(obs, deterministic=self.deterministic, rng=rng))
        if hasattr(self.expert, "predict"):
            return np.asarray(self.expert.predict(obs, deterministic=self.deterministic)[0])
        return np.asarray(self.expert(obs))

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
