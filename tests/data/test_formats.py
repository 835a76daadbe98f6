import json
import os
import zipfile

import numpy as np
import pytest

from moma.data import Dataset, Trajectory, load_demos, save_demos
from moma.data.formats import FORMAT_VERSION
from moma.errors import DataError


def cartpole_like(n=3, T=6, final=True):
    rng = np.random.default_rng(1)
    return Dataset(
        [
            Trajectory(
                obs=rng.normal(size=(T + final, 4)).astype(np.float32),
                acts=rng.integers(0, 2, size=T),
                rewards=np.ones(T) if i != 1 else None,
                terminated=i == 0,
                truncated=i == 2,
                meta={"seed": 10 + i, "return": float(T)},
            )
            for i in range(n)
        ],
        env_id="CartPole-v1",
        meta={"expert": "test"},
    )


def test_round_trip_keeps_everything(tmp_path):
    d = cartpole_like()
    path = save_demos(d, tmp_path / "d.npz")
    e = load_demos(path, env_id="CartPole-v1")
    assert e.env_id == "CartPole-v1" and e.meta == {"expert": "test"} and len(e) == 3
    for a, b in zip(d, e):
        np.testing.assert_array_equal(a.obs, b.obs)
        np.testing.assert_array_equal(a.acts, b.acts)
        assert (a.rewards is None) == (b.rewards is None)
        assert (a.terminated, a.truncated) == (b.terminated, b.truncated)
        assert b.meta["seed"] == a.meta["seed"] and b.meta["index"] is not None
    # moma's files load without pickle
    with np.load(path, allow_pickle=False) as z:
        assert int(z["format_version"]) == FORMAT_VERSION


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "d.npz"
    save_demos(cartpole_like(), path)
    before = path.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(RuntimeError):
        save_demos(cartpole_like(n=5), path)
    assert path.read_bytes() == before  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]  # no temporary left behind


def test_truncated_file(tmp_path):
    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"cut.npz: truncated or corrupt"):
        load_demos(tmp_path / "cut.npz")


def test_corrupt_and_foreign_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(DataError, match="junk.npz: truncated or corrupt"):
        load_demos(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(DataError, match="other.npz: not a demonstration file"):
        load_demos(tmp_path / "other.npz")
    with pytest.raises(DataError, match="no such file"):
        load_demos(tmp_path / "missing.npz")


def _rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(path, **arrays)


def test_unknown_format_version(tmp_path):
    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    _rewrite(path, format_version=np.array(99))
    with pytest.raises(DataError, match=r"field 'format_version' is 99.*newer moma"):
        load_demos(path)


def test_inconsistent_lengths_in_file(tmp_path):
    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    _rewrite(path, lengths=np.array([6, 6, 7]))
    with pytest.raises(DataError, match="field 'acts' has 18 rows, the lengths say 19"):
        load_demos(path)


def test_nan_in_file_names_file_and_trajectory(tmp_path):
    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    with np.load(path) as z:
        obs = z["obs"].copy()
    obs[7 + 3, 2] = np.nan  # trajectory 1 starts after trajectory 0's 7 observations
    _rewrite(path, obs=obs)
    with pytest.raises(DataError, match=r"d.npz, trajectory 1: field 'obs': expected finite values, found nan at step 3"):
        load_demos(path)


def test_shape_mismatch_with_environment(tmp_path):
    bad = Dataset([Trajectory(obs=np.zeros((4, 3)), acts=np.zeros(3, dtype=np.int64))])
    path = save_demos(bad, tmp_path / "d.npz")
    with pytest.raises(DataError, match=r"trajectory 0: field 'obs': expected observations of shape \(4,\)"):
        load_demos(path, env_id="CartPole-v1")
    cont = Dataset([Trajectory(obs=np.zeros((4, 3)), acts=np.zeros((3, 2)))])
    path = save_demos(cont, tmp_path / "p.npz")
    with pytest.raises(DataError, match=r"field 'acts': expected actions of shape \(1,\)"):
        load_demos(path, env_id="Pendulum-v1")


def test_discrete_action_out_of_range(tmp_path):
    acts = np.array([0, 1, 2, 1])
    d = Dataset([Trajectory(obs=np.zeros((5, 4)), acts=acts), Trajectory(obs=np.zeros((5, 4)), acts=np.array([0, 1, 1, 0]))])
    path = save_demos(Dataset([d[1], d[0]]), tmp_path / "d.npz")
    with pytest.raises(DataError, match=r"d.npz, trajectory 1: field 'acts': discrete action 2 at step 2 is out of range, expected 0..1"):
        load_demos(path, env_id="CartPole-v1")


def _paper_style(path, trajs, env="CartPole-v1"):
    arrays = {"env": np.array(env), "num_trajs": np.array(len(trajs)), "mean_reward": np.array(1.0), "std_reward": np.array(0.0)}
    for i, t in enumerate(trajs):
        arrays[str(i)] = np.array(t, dtype=object)
    np.savez(path, **arrays)


def test_paper_format_needs_trust_and_says_why(tmp_path):
    path = tmp_path / "demos.npz"
    _paper_style(path, [{"states": np.zeros((500, 4)), "actions": np.zeros(500, dtype=np.int64)}, {"states": np.zeros((20, 4)), "actions": np.ones(20, dtype=np.int64)}])
    with pytest.raises(DataError, match=r"pickled Python objects.*arbitrary code.*trusted=True \(CLI: --trusted\)"):
        load_demos(path)
    d = load_demos(path, trusted=True, env_id="CartPole-v1")
    assert len(d) == 2 and not d[0].has_final_obs
    # CartPole's limit is 500 steps: a 500-step episode was truncated, a 20-step one terminated
    assert d[0].truncated and not d[0].terminated and d[1].terminated
    assert d.meta["mean_reward"] == 1.0


def test_paper_format_bad_entry(tmp_path):
    path = tmp_path / "demos.npz"
    _paper_style(path, [{"states": np.zeros((5, 4)), "actions": np.zeros(5, dtype=np.int64)}, {"obs": np.zeros(3)}])
    with pytest.raises(DataError, match=r"demos.npz, trajectory 1: expected a dict with 'states' and 'actions'"):
        load_demos(path, trusted=True)
    _paper_style(path, [{"states": np.zeros((0, 4)), "actions": np.zeros(0, dtype=np.int64)}])
    with pytest.raises(DataError, match=r"trajectory 0: empty trajectory"):
        load_demos(path, trusted=True)


@pytest.mark.parametrize(
    "env,n,obs_dim,discrete",
    [("HalfCheetahBulletEnv-v0", 25, 26, False), ("AntBulletEnv-v0", 25, 28, False), ("LunarLander-v2", 25, 8, True), ("CartPole-v1", 10, 4, True)],
)
def test_the_papers_demos_load_and_feed_minibatches(paper_dir, env, n, obs_dim, discrete):
    from moma.data import MinibatchSampler

    d = load_demos(paper_dir / env / "demos.npz", trusted=True)
    assert len(d) == n and d.obs_shape == (obs_dim,) and d.discrete == discrete
    d.check_spaces(*__import__("moma.envs", fromlist=["env_spaces"]).env_spaces(d.env_id))
    obs, acts = d.first(5).pairs()
    batch = MinibatchSampler({"obs": obs, "acts": acts}, batch_size=64, seed=0).sample()
    assert batch["obs"].shape == (64, obs_dim)


def test_minari_round_trip(tmp_path, monkeypatch):
    pytest.importorskip("minari")
    pytest.importorskip("h5py")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    from moma.data.minari_io import export_minari, load_minari

    d = cartpole_like(n=2)
    d = Dataset([t.replace(rewards=np.ones(len(t))) for t in d], env_id="CartPole-v1")
    export_minari(d, "moma/test-v0", "CartPole-v1")
    e = load_demos("minari:moma/test-v0", env_id="CartPole-v1")
    assert len(e) == 2 and e.env_id == "CartPole-v1"
    np.testing.assert_array_equal(e[1].obs, d[1].obs)
    assert e[0].terminated and not e[1].terminated
    no_final = Dataset([Trajectory(obs=np.zeros((3, 4)), acts=np.zeros(3, dtype=np.int64))])
    with pytest.raises(DataError, match="trajectory 0: Minari episodes need the final observation"):
        export_minari(no_final, "moma/test2-v0", "CartPole-v1")
