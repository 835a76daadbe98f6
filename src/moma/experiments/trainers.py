"""The experiment runner's trainer for moma's eight algorithms: a spec becomes a learner, through
the public API (``moma.algorithms.get_learner``), trained by ``moma.training.train`` in the run's
folder. The runner calls ``train_run(spec, ctx)``; nothing below the runner knows specs."""

from __future__ import annotations

from moma.experiments.context import RunContext
from moma.experiments.spec import RunSpec


def build_learner(spec: RunSpec, ctx: RunContext | None = None):
    """The learner a spec describes: the algorithm's config for the environment (its preset) with
    the spec's overrides (written to the run's config.json when ``ctx`` is given), its
    demonstrations (the first ``spec.n_trajectories``, or the config's ``n_trajectories``)."""
    from moma.algorithms import get_learner
    from moma.config import replace_checked
    from moma.data import load_demos
    from moma.errors import ConfigError

    cls = get_learner(spec.algorithm)
    defaults = cls.config_for(spec.env)
    cfg = ctx.config(defaults) if ctx is not None else replace_checked(defaults, dict(spec.overrides), where=spec.run_id)
    demos = None
    if "demos" in cls.needs:
        if spec.data is None:
            raise ConfigError(f"{spec.algorithm} needs demonstrations: give the spec's data (moma train {spec.algorithm} --demos FILE)")
        demos = load_demos(spec.data, trusted=spec.trusted, env_id=spec.env)
        k = spec.n_trajectories or getattr(cfg, "n_trajectories", None)
        if k:
            demos = demos.first(int(k))  # a DataError naming the file when it holds fewer
    return cls(spec.env, demos=demos, config=cfg, seed=spec.seed, device=getattr(ctx, "device", "cpu"))


def train_run(spec: RunSpec, ctx: RunContext) -> dict[str, float]:
    """The trainer contract of ``moma.experiments`` for every algorithm of ``moma.algorithms``."""
    from moma.training import train

    learner = build_learner(spec, ctx)
    result = train(learner, folder=ctx)
    if spec.env == "moma/Forest-v0" and learner.unit == "rounds":
        from moma.experiments.forest_figures import forest_figure

        forest_figure({spec.algorithm: learner.policy}, ctx.run_dir / "forest.png", seed=spec.seed)
    return result.metrics
