"""Run ids are stable, readable and change with any field."""

from __future__ import annotations

import pytest

from moma.errors import ConfigError
from moma.experiments import RunSpec


def test_id_has_a_readable_prefix_and_a_hash_of_the_content():
    spec = RunSpec("bc", "HalfCheetahBulletEnv-v0", seed=0, n_trajectories=5, data="d.npz")
    prefix, digest = spec.run_id.rsplit("-", 1)
    assert prefix == "bc-HalfCheetahBulletEnv-v0-n5-s0"
    assert len(digest) == 8 and int(digest, 16) >= 0
    # Computed from content only: a second, equal spec (overrides in another order) has the same id.
    a = RunSpec("toy", "e", overrides={"b": 1, "a": [1, 2]})
    b = RunSpec("toy", "e", overrides={"a": [1, 2], "b": 1})
    assert a.run_id == b.run_id and a == b and hash(a) == hash(b)
    assert a.run_id == "toy-e-s0-" + a.run_id[-8:]


def test_any_field_changes_the_id():
    base = RunSpec("bc", "env", seed=1, n_trajectories=5, data="x", overrides={"lr": 1e-3})
    variants = [
        RunSpec("bc", "env", seed=2, n_trajectories=5, data="x", overrides={"lr": 1e-3}),
        RunSpec("bc", "env", seed=1, n_trajectories=6, data="x", overrides={"lr": 1e-3}),
        RunSpec("bc", "env", seed=1, n_trajectories=5, data="y", overrides={"lr": 1e-3}),
        RunSpec("bc", "env", seed=1, n_trajectories=5, data="x", overrides={"lr": 1e-4}),
        RunSpec("bc", "env", seed=1, n_trajectories=5, data="x", overrides={"lr": 1e-3}, trusted=True),
        RunSpec("advil", "env", seed=1, n_trajectories=5, data="x", overrides={"lr": 1e-3}),
    ]
    ids = {v.run_id for v in variants} | {base.run_id}
    assert len(ids) == len(variants) + 1


def test_round_trip_and_odd_env_names():
    spec = RunSpec("dagger", "moma/Forest-v0", seed=3, overrides={"rounds": 2})
    assert RunSpec.from_dict(spec.to_dict()) == spec
    assert "/" not in spec.run_id and spec.run_id.startswith("dagger-moma_Forest-v0-s3-")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"seed": -1},
        {"seed": 1.5},
        {"n_trajectories": 0},
        {"overrides": {"x": float("nan")}},
        {"overrides": {"x": object()}},
        {"overrides": {1: 2}},
    ],
)
def test_bad_specs_are_config_errors(kwargs):
    with pytest.raises(ConfigError):
        RunSpec("bc", "env", **kwargs)
