"""Run an interactive learner to its config's rounds through the public API, for the tests."""

from __future__ import annotations

from types import SimpleNamespace

import moma


def run_rounds(cls, env_id, cfg, seed=0, expert=None, **_ignored):
    """(policy, evals with each point's round, aggregate, core) of ``moma.train`` on ``cls``."""
    learner = cls(env_id, config=cfg, seed=seed, expert=expert)
    result = moma.train(learner, progress=False, verbose=False)
    evals = [dict(e, round=e["step"]) for e in result.evals]
    return SimpleNamespace(policy=learner.policy, evals=evals, aggregate=learner.aggregate, trainer=learner.core, learner=learner)


def build(module, spec, cfg):
    """The SB3 model (and GAIL's discriminator state) of the learner a spec describes, with ``cfg``."""
    from moma.data import load_demos

    cls = moma.get_learner(spec.algorithm)
    demos = load_demos(spec.data, trusted=spec.trusted, env_id=spec.env)
    demos = demos.first(spec.n_trajectories or cfg.n_trajectories)
    learner = cls(spec.env, demos=demos, config=cfg, seed=spec.seed)
    return (learner.model, learner.extra) if spec.algorithm == "gail" else learner.model
