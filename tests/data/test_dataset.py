import numpy as np
import pytest
import torch

from moma.data import ActionScaler, Dataset, MinibatchSampler, Trajectory
from moma.errors import DataError


def traj(T, start, final=True, terminated=False, truncated=False):
    obs = np.arange(start, start + T + final, dtype=np.float32)[:, None].repeat(2, 1)
    acts = np.arange(start, start + T, dtype=np.float32)[:, None]
    return Trajectory(obs=obs, acts=acts, rewards=np.ones(T), terminated=terminated, truncated=truncated)


@pytest.fixture
def ds():
    return Dataset([traj(3, 0, terminated=True), traj(2, 10, truncated=True), traj(4, 100, final=False)], env_id="X")


def test_pairs_are_every_step(ds):
    obs, acts = ds.pairs()
    assert obs.shape == (9, 2) and acts.shape == (9, 1)
    np.testing.assert_array_equal(acts[:, 0], [0, 1, 2, 10, 11, 100, 101, 102, 103])
    np.testing.assert_array_equal(obs[:, 0], acts[:, 0])  # s_t is the observation before a_t


def test_transitions_keep_termination_apart_from_truncation(ds):
    tr = ds.transitions()
    # traj 0: 3 steps, traj 1: 2 steps, traj 2 has no final obs: 3 of its 4 steps
    assert len(tr) == 8 and ds.missing_next_obs() == 1
    np.testing.assert_array_equal(tr.next_obs[:, 0], tr.obs[:, 0] + 1)
    np.testing.assert_array_equal(tr.terminated, [0, 0, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(tr.truncated, [0, 0, 0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(tr.traj_index, [0, 0, 0, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(tr.step, [0, 1, 2, 0, 1, 0, 1, 2])


def test_first_k_and_initial_obs(ds):
    assert len(ds.first(2)) == 2 and ds.first(2).env_id == "X"
    np.testing.assert_array_equal(ds.initial_obs()[:, 0], [0, 10, 100])
    with pytest.raises(DataError, match="first 4"):
        ds.first(4)


def test_mixed_shapes_are_refused():
    with pytest.raises(DataError, match="trajectory 1: field 'obs'"):
        Dataset([traj(2, 0), Trajectory(obs=np.zeros((3, 5)), acts=np.zeros((2, 1)))])
    with pytest.raises(DataError, match="at least one"):
        Dataset([])


def test_normalizer_matches_numpy(ds):
    norm = ds.obs_normalizer()
    obs, _ = ds.pairs()
    z = norm(obs)
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-6)
    np.testing.assert_allclose(z.std(0), 1, atol=1e-6)
    zt = norm(torch.as_tensor(obs))
    np.testing.assert_allclose(zt.numpy(), z, atol=1e-6)
    np.testing.assert_allclose(norm.inverse(z), obs, atol=1e-3)


def test_action_scaler_round_trip_and_bounds():
    s = ActionScaler(np.array([-2.0, 0.0]), np.array([2.0, 10.0]))
    np.testing.assert_allclose(s.to_unit(np.array([[-2.0, 0.0], [2.0, 10.0], [0.0, 5.0]])), [[-1, -1], [1, 1], [0, 0]])
    a = np.array([[0.3, 7.0]])
    np.testing.assert_allclose(s.from_unit(s.to_unit(a)), a, atol=1e-6)
    np.testing.assert_allclose(s.from_unit(torch.tensor([[0.0, 0.0]])).numpy(), [[0.0, 5.0]])
    with pytest.raises(DataError, match="finite bounds"):
        ActionScaler(np.array([-np.inf]), np.array([1.0]))


def test_sampler_is_seeded_aligned_and_typed():
    obs = np.arange(100, dtype=np.float64)[:, None] * np.ones((1, 3))
    acts = np.arange(100)
    a = MinibatchSampler({"obs": obs, "acts": acts}, batch_size=16, seed=5)
    b = MinibatchSampler({"obs": obs, "acts": acts}, batch_size=16, seed=5)
    x, y = a.sample(), b.sample()
    assert x["obs"].dtype == torch.float32 and x["acts"].dtype == torch.int64 and x["obs"].shape == (16, 3)
    torch.testing.assert_close(x["obs"], y["obs"])
    torch.testing.assert_close(x["obs"][:, 0].long(), x["acts"])  # rows stay aligned
    state = a.state_dict()
    nxt = a.sample()
    a.load_state_dict(state)
    torch.testing.assert_close(a.sample()["acts"], nxt["acts"])
    with pytest.raises(DataError, match="same length"):
        MinibatchSampler({"obs": obs, "acts": acts[:5]}, batch_size=4)
