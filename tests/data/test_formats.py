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


# -- malformed files: every field's type and shape, every declared size, before any allocation ----


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"format_version": np.array(1.5)}, r"field 'format_version': expected an integer scalar, got float64"),
        ({"format_version": np.array([1, 1])}, r"field 'format_version': expected an integer scalar, got int64 of shape \(2,\)"),
        ({"format_version": np.array("1")}, r"field 'format_version': expected an integer scalar"),
        ({"lengths": np.array([6.0, 6.0, 6.0])}, r"field 'lengths': expected a 1-d array of integers, got float64"),
        ({"obs_lengths": np.array([7.0, 7.0, 7.0])}, r"field 'obs_lengths': expected a 1-d array of integers"),
        ({"lengths": np.array([[6, 6, 6]])}, r"field 'lengths': expected a 1-d array of integers, got int64 of shape \(1, 3\)"),
        ({"has_rewards": np.array([1, 1, 1])}, r"field 'has_rewards': expected a 1-d array of booleans"),
        ({"obs": np.array(3.0)}, r"field 'obs': expected an array of numbers with at least one dimension"),
        ({"acts": np.array(["a"] * 18)}, r"field 'acts': expected an array of numbers"),
        ({"header": np.array("[1, 2]")}, r"field 'header': expected a JSON object, got a list"),
        ({"header": np.array('{"env_id": 3}')}, r"field 'header': 'env_id' must be a string or null, got a number"),
        ({"header": np.array('{"meta": [1]}')}, r"field 'header': 'meta' must be an object or null, got a list"),
        ({"header": np.array("[" * 100_000 + "]" * 100_000)}, r"field 'header' is not valid JSON"),
        ({"meta": np.array('{"a": 1}')}, r"field 'meta': expected a JSON list, got an object"),
        ({"meta": np.array('[[1], {}, {}]')}, r"d.npz, trajectory 0: field 'meta': expected a JSON object, got a list"),
        ({"lengths": np.array([-6, 12, 12])}, r"trajectory 0: field 'lengths' is -6, expected at least 1 step"),
        ({"obs_lengths": np.array([7, 9, 5])}, r"trajectory 1: field 'obs_lengths' is 9, expected 6 or 7"),
        # int64 sums wrap around; the check adds Python integers
        ({"lengths": np.array([2**62] * 3), "obs_lengths": np.array([2**62] * 3)}, r"field 'obs' has 21 rows, the lengths say 13835058055282163712"),
        ({"__moma_format__": np.array("other")}, r"field '__moma_format__' is 'other', expected 'moma-demos'"),
    ],
)
def test_malformed_fields_name_the_file_and_the_field(tmp_path, changes, message):
    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    _rewrite(path, **changes)
    with pytest.raises(DataError, match=message):
        load_demos(path)


def _npz_with_member(path, name, member: bytes):
    """A valid demo file whose member ``name`` is replaced by raw .npy bytes."""
    with np.load(save_demos(cartpole_like(), path), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    with zipfile.ZipFile(path, "w") as zf:
        for key, value in arrays.items():
            if key == name:
                zf.writestr(f"{key}.npy", member)
            else:
                with zf.open(f"{key}.npy", "w") as handle:
                    np.lib.format.write_array(handle, value)


def _npy_header(shape, descr="<f8") -> bytes:
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": descr, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def test_a_header_declaring_more_than_the_file_holds_is_refused_before_allocating(tmp_path):
    path = tmp_path / "d.npz"
    _npz_with_member(path, "obs", _npy_header((10**12, 4)) + b"\0" * 64)  # 32 TB declared, 64 bytes held
    with pytest.raises(DataError, match=r"d.npz: field 'obs': its header declares shape \(1000000000000, 4\) .* the file holds 64 bytes"):
        load_demos(path)
    _npz_with_member(path, "obs", _npy_header((7, 4), descr="|O") + b"\0" * 64)
    with pytest.raises(DataError, match=r"field 'obs': expected an array of numbers .* got object"):
        load_demos(path)
    _npz_with_member(path, "obs", b"\x93NUMPY\x01\x00\xff\xff{garbage")
    with pytest.raises(DataError, match=r"field 'obs' is truncated or corrupt"):
        load_demos(path)


def test_a_zip_member_declaring_more_than_its_compressed_bytes_is_refused(tmp_path):
    import struct

    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    data = bytearray(path.read_bytes())
    # the central directory's uncompressed size of the first member: claim 1 TB
    central = data.index(b"PK\x01\x02")
    struct.pack_into("<I", data, central + 24, 0xFFFFFFF0)
    path.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"d.npz: member .* declares 4294967280 bytes, more than its .* stored bytes can hold"):
        load_demos(path)


def test_non_regular_files_are_refused_with_what_they_are(tmp_path):
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    with pytest.raises(DataError, match=r"pipe.npz: is a FIFO \(named pipe\), not a regular file"):
        load_demos(fifo)  # would block forever on open()
    with pytest.raises(DataError, match=r"/dev/zero: is a character device, not a regular file"):
        load_demos("/dev/zero")
    with pytest.raises(DataError, match=r"is a folder"):
        load_demos(tmp_path)
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    with pytest.raises(DataError, match=r"a: too many levels of symbolic links \(a link loop\)"):
        load_demos(tmp_path / "a")
    (tmp_path / "dangling.npz").symlink_to(tmp_path / "gone.npz")
    with pytest.raises(DataError, match=r"dangling.npz: no such file: it is a symbolic link to .*gone.npz"):
        load_demos(tmp_path / "dangling.npz")
    # a link to a good file is followed
    (tmp_path / "link.npz").symlink_to(save_demos(cartpole_like(), tmp_path / "d.npz"))
    assert len(load_demos(tmp_path / "link.npz")) == 3


def test_an_unreadable_file_says_permission_denied(tmp_path, monkeypatch):
    path = save_demos(cartpole_like(), tmp_path / "d.npz")
    if os.geteuid() != 0:  # root reads anything: simulate below
        path.chmod(0)
        with pytest.raises(DataError, match=r"d.npz: permission denied"):
            load_demos(path)
        path.chmod(0o644)
    real_open = os.open

    def denied(p, *args, **kwargs):
        if str(p) == str(path):
            raise PermissionError(13, "Permission denied", str(p))
        return real_open(p, *args, **kwargs)

    monkeypatch.setattr(os, "open", denied)
    with pytest.raises(DataError, match=r"d.npz: permission denied: this user cannot read it"):
        load_demos(path)


def test_continuous_actions_outside_the_bounds_are_refused(tmp_path):
    inside = Trajectory(obs=np.zeros((4, 3)), acts=np.array([[-2.0], [2.0000001], [1.0]], dtype=np.float32))
    far = Trajectory(obs=np.zeros((4, 3)), acts=np.array([[0.0], [1e6], [0.0]]))
    path = save_demos(Dataset([inside, far]), tmp_path / "p.npz")
    with pytest.raises(
        DataError, match=r"p.npz, trajectory 1: field 'acts': action 1e\+06 at step 1, element \(0,\) is above the high bound 2 of the action space \[-2, 2\]"
    ):
        load_demos(path, env_id="Pendulum-v1")
    low = Trajectory(obs=np.zeros((3, 3)), acts=np.array([[0.0], [-2.5]]))
    path = save_demos(Dataset([low]), tmp_path / "q.npz")
    with pytest.raises(DataError, match=r"q.npz, trajectory 0: .* -2.5 at step 1, .* below the low bound -2"):
        load_demos(path, env_id="Pendulum-v1")
    assert len(load_demos(save_demos(Dataset([inside]), tmp_path / "ok.npz"), env_id="Pendulum-v1")) == 1


def test_discrete_states_out_of_range_are_refused():
    import gymnasium as gym

    d = Dataset([Trajectory(obs=np.array([0, 1, 7]), acts=np.array([0, 1, 0]))], source="t.npz")
    with pytest.raises(DataError, match=r"t.npz, trajectory 0: field 'obs': discrete state 7 at step 2 is out of range, expected 0..4"):
        d.check_spaces(gym.spaces.Discrete(5), gym.spaces.Discrete(2))


def test_an_unknown_env_id_in_the_header_warns_naming_it(tmp_path):
    d = Dataset(cartpole_like().trajectories, env_id="NoSuchEnv-v9")
    path = save_demos(d, tmp_path / "d.npz")
    with pytest.warns(UserWarning, match=r"d.npz: field 'header' names env_id 'NoSuchEnv-v9', which neither moma nor Gymnasium knows"):
        assert load_demos(path).env_id == "NoSuchEnv-v9"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_demos(save_demos(cartpole_like(), tmp_path / "known.npz"))  # CartPole-v1: no warning


def test_a_minari_import_keeps_the_seeds_and_the_metadata_its_export_wrote(tmp_path, monkeypatch):
    pytest.importorskip("minari")
    pytest.importorskip("h5py")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    from moma.data.minari_io import export_minari

    d = cartpole_like(n=3)
    d = Dataset([t.replace(rewards=np.ones(len(t)), meta={"seed": 40 + i} if i != 1 else {}) for i, t in enumerate(d)],
                env_id="CartPole-v1", source="cartpole.npz")
    export_minari(d, "moma/seeds-v0", "CartPole-v1", author="Ada", author_email="ada@example.org")
    e = load_demos("minari:moma/seeds-v0")
    assert [t.meta.get("seed") for t in e] == [40, None, 42]
    assert {k: e.meta[k] for k in ("format", "minari_id", "author", "author_email", "algorithm_name", "description")} == {
        "format": "minari", "minari_id": "moma/seeds-v0", "author": ["Ada"], "author_email": ["ada@example.org"],
        "algorithm_name": "moma", "description": "exported by moma from cartpole.npz"}
    monkeypatch.setenv("MOMA_MAX_READ_BYTES", "100")  # the episodes need more than 100 bytes
    with pytest.raises(DataError, match=r"^minari:moma/seeds-v0: its 3 episodes of \d+ steps in all \(as its metadata counts them\) would need \d+ bytes, more than moma reads from one file \(100 bytes\).*MOMA_MAX_READ_BYTES"):
        load_demos("minari:moma/seeds-v0")
