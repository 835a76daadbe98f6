import numpy as np
import pytest

from moma.data import Trajectory
from moma.errors import DataError


def make(T=5, obs_dim=3, act_dim=2, final=True, **kw):
    rng = np.random.default_rng(0)
    return Trajectory(
        obs=rng.normal(size=(T + final, obs_dim)).astype(np.float32),
        acts=rng.normal(size=(T, act_dim)).astype(np.float32),
        **kw,
    )


def test_valid_trajectory_is_frozen_and_knows_its_shape():
    t = make(rewards=np.ones(5), terminated=True, meta={"seed": 3})
    assert len(t) == 5 and t.has_final_obs and not t.discrete
    assert t.ret == 5.0
    with pytest.raises(ValueError):
        t.obs[0, 0] = 1.0  # read-only
    with pytest.raises(TypeError):
        t.meta["seed"] = 4  # read-only mapping
    with pytest.raises(AttributeError):
        t.terminated = False  # frozen dataclass


def test_without_final_obs():
    t = make(final=False)
    assert not t.has_final_obs and t.ret is None


def test_empty_trajectory_is_an_error():
    with pytest.raises(DataError, match="empty trajectory"):
        Trajectory(obs=np.zeros((1, 3)), acts=np.zeros((0, 2)))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_name_the_field_and_step(bad):
    obs = np.zeros((4, 3))
    obs[2, 1] = bad
    with pytest.raises(DataError, match=r"field 'obs'.*step 2"):
        Trajectory(obs=obs, acts=np.zeros((3, 1)), meta={"source": "f.npz", "index": 7})
    acts = np.zeros((3, 1))
    acts[1, 0] = bad
    with pytest.raises(DataError, match=r"f.npz, trajectory 7: field 'acts'"):
        Trajectory(obs=np.zeros((4, 3)), acts=acts, meta={"source": "f.npz", "index": 7})
    with pytest.raises(DataError, match="field 'rewards'"):
        Trajectory(obs=np.zeros((4, 3)), acts=np.zeros((3, 1)), rewards=np.array([0.0, bad, 0.0]))


def test_length_mismatch_and_both_endings():
    with pytest.raises(DataError, match="expected 3 or 4 observations"):
        Trajectory(obs=np.zeros((6, 3)), acts=np.zeros((3, 1)))
    with pytest.raises(DataError, match=r"'rewards': expected shape \(3,\)"):
        Trajectory(obs=np.zeros((4, 3)), acts=np.zeros((3, 1)), rewards=np.zeros(2))
    with pytest.raises(DataError, match="not both"):
        Trajectory(obs=np.zeros((4, 3)), acts=np.zeros((3, 1)), terminated=True, truncated=True)
