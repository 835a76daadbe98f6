"""Trainers register by import path; every figure of the paper builds its grid."""

from __future__ import annotations

import pytest

from moma.errors import ConfigError
from moma.experiments import TrainerNotAvailable, get_figure, register_trainer
from moma.experiments import registry
from moma.experiments.registry import check_trainers, trainer_target
from moma.experiments.toy import train_run


@pytest.fixture(autouse=True)
def _clean_registry(monkeypatch):
    monkeypatch.setattr(registry, "_TRAINERS", dict(registry._TRAINERS))


def test_register_by_path_or_by_top_level_function():
    register_trainer("mine", "moma.experiments.toy:train_run")
    assert trainer_target("mine") == "moma.experiments.toy:train_run"
    register_trainer("mine2", train_run)
    assert trainer_target("mine2") == "moma.experiments.toy:train_run"
    check_trainers(["mine", "mine2", "toy"], "test")


def test_functions_workers_cannot_import_are_refused():
    with pytest.raises(ConfigError, match="cannot be imported by a worker"):
        register_trainer("lam", lambda spec, ctx: {})
    with pytest.raises(ConfigError, match="module:function"):
        register_trainer("bad", "moma.experiments.toy.train_run")


def test_missing_and_broken_trainers_say_why():
    register_trainer("later", "moma.not_yet_written:train_run")
    register_trainer("typo", "moma.experiments.toy:trian_run")
    with pytest.raises(TrainerNotAvailable, match=r"later \(moma.not_yet_written:train_run\), not written yet"):
        check_trainers(["later"], "figure 'x'")
    with pytest.raises(TrainerNotAvailable, match="moma.experiments.toy has no trian_run"):
        check_trainers(["typo", "toy"], "figure 'x'")


# (figure, paper-scale runs): the grids of the paper.
GRIDS = {
    "offline": 3 * 2 * 5 * 5,  # algorithms x envs x data sizes x seeds
    "online": 3 * 2 * 5,
    "adril-sampling": 2 * 5,
    "lunarlander": 2 * 5,
    "forest": 2 * 10,
    "bounds": 3 * 6,  # moments x horizons (exact: one seed)
}


@pytest.mark.parametrize("name", list(GRIDS))
def test_paper_figures_build_their_grids(name):
    fig = get_figure(name)
    paper, quick = fig.runs("paper"), fig.runs("quick")
    assert len(paper) == GRIDS[name]
    assert 0 < len(quick) < len(paper)
    assert all(fig.estimate_s(s, "paper") >= fig.estimate_s(s, "quick") > 0 for s in quick)
    lines = {fig.line(s) for s in paper}
    assert len(lines) >= 2
    if fig.x_axis in ("n_trajectories", "horizon"):
        assert all(fig.x_of(s) is not None for s in paper)
    for env in fig.expert:
        assert env in {s.env for s in paper}
    with pytest.raises(ConfigError):
        fig.runs("huge")


def test_offline_paper_grid_matches_the_paper():
    runs = get_figure("offline").runs("paper")
    assert sorted({s.n_trajectories for s in runs}) == [5, 10, 15, 20, 25]
    assert sorted({s.seed for s in runs}) == [0, 1, 2, 3, 4]
    # AdVIL's budget (C.3: 50k steps on HalfCheetah, 100k on Ant): its preset, as the trainer applies it
    from moma import AdVIL

    advil = {s.env: AdVIL.config_for(s.env, **s.overrides).steps for s in runs if s.algorithm == "advil"}
    assert advil == {"HalfCheetahBulletEnv-v0": 50_000, "AntBulletEnv-v0": 100_000}
    assert all(s.trusted and s.data.endswith(f"{s.env}/demos.npz") for s in runs)


def test_every_paper_figure_override_is_a_field_of_its_algorithms_config():
    """The quick scale shortens training through Config fields: a renamed field must fail here,
    not hours into a sweep."""
    import dataclasses
    import importlib

    from moma.experiments import get_figure

    for name in ("offline", "online", "adril-sampling", "lunarlander", "forest"):
        for scale in ("quick", "paper"):
            for spec in get_figure(name).runs(scale):
                config = importlib.import_module(f"moma.algorithms.{spec.algorithm}").Config
                fields = {f.name for f in dataclasses.fields(config)}
                assert set(spec.overrides) <= fields, (name, scale, spec.algorithm, set(spec.overrides) - fields)


def test_every_paper_run_kind_has_a_measured_time_estimate():
    # a kind missing from the table silently falls back to a generic minute per run
    from moma.experiments.figures import _SECONDS

    for name in GRIDS:
        for scale in ("paper", "quick"):
            missing = {s.algorithm for s in get_figure(name).runs(scale)} - {a for a, sc in _SECONDS if sc == scale}
            assert not missing, f"{name} ({scale}): no time estimate for {sorted(missing)}"
