"""moma's files under random damage: every demonstrations file either loads as a valid Dataset or
raises DataError (naming the file), never another exception and never a hang; saved learners,
policies, state files and run records alike load or raise one line of MomaError naming the file."""

import io

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from moma.data import Dataset, Trajectory, load_demos, save_demos
from moma.errors import DataError

FIELDS = ["__moma_format__", "format_version", "header", "obs", "obs_lengths", "acts", "lengths", "rewards",
          "has_rewards", "terminated", "truncated", "meta"]
SETTINGS = settings(max_examples=60, deadline=5000, suppress_health_check=[HealthCheck.too_slow])


def _valid(compressed: bool) -> bytes:
    rng = np.random.default_rng(0)
    trajs = [
        Trajectory(obs=rng.normal(size=(T + 1, 3)).astype(np.float32), acts=rng.normal(size=(T, 1)),
                   rewards=rng.normal(size=T), truncated=i == 1, meta={"seed": i})
        for i, T in enumerate([4, 2, 3])
    ]
    path = save_demos(Dataset(trajs, env_id="Pendulum-v1", meta={"k": 1}), _scratch() / "valid.npz")
    if compressed:
        return path.read_bytes()
    buffer = io.BytesIO()
    with np.load(path, allow_pickle=False) as z:
        np.savez(buffer, **{k: z[k] for k in z.files})  # stored members: flips reach the arrays themselves
    return buffer.getvalue()


_DIR = []


def _scratch():
    if not _DIR:
        import tempfile
        from pathlib import Path

        _DIR.append(Path(tempfile.mkdtemp(prefix="moma-fuzz-")))
    return _DIR[0]


VALID = {True: _valid(True), False: _valid(False)}


def _loads_or_data_error(data: bytes) -> None:
    path = _scratch() / "case.npz"
    path.write_bytes(data)
    try:
        dataset = load_demos(path)
    except DataError as err:
        assert str(path) in str(err), err  # names the file
        return
    assert isinstance(dataset, Dataset) and len(dataset) >= 1
    for traj in dataset:
        assert np.isfinite(traj.obs).all() and np.isfinite(traj.acts).all()


@pytest.mark.timeout(60)
@SETTINGS
@given(compressed=st.booleans(), flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=8))
def test_byte_flips(compressed, flips):
    data = bytearray(VALID[compressed])
    for where, xor in flips:
        data[int(where * len(data))] ^= xor
    _loads_or_data_error(bytes(data))


@pytest.mark.timeout(60)
@SETTINGS
@given(compressed=st.booleans(), keep=st.floats(0, 1, exclude_max=True))
def test_truncations(compressed, keep):
    data = VALID[compressed]
    _loads_or_data_error(data[: int(keep * len(data))])


_dtypes = st.one_of(
    hnp.boolean_dtypes(), hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(), hnp.floating_dtypes(),
    hnp.complex_number_dtypes(), hnp.unicode_string_dtypes(max_len=4), hnp.byte_string_dtypes(max_len=4),
    hnp.datetime64_dtypes(),
)
_arrays = st.one_of(
    hnp.arrays(_dtypes, hnp.array_shapes(min_dims=0, max_dims=3, max_side=8)),
    st.sampled_from(["", "[]", "{}", "[{}, {}, {}]", '{"env_id": null}', "null", "1e999", '{"meta": 1}']).map(np.array),
    st.just(np.array([{"a": 1}], dtype=object)),  # needs pickle: must be refused, not unpickled
)


@pytest.mark.timeout(60)
@SETTINGS
@given(field=st.sampled_from(FIELDS), value=st.one_of(st.none(), _arrays))
def test_field_replacements(field, value):
    with np.load(io.BytesIO(VALID[True]), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if value is None:
        del arrays[field]
    else:
        arrays[field] = value
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    _loads_or_data_error(buffer.getvalue())


# -- every other file moma opens: learner zips, policies, state files, run records ---------------

def _refused_or_loaded(load, data: bytes, name: str):
    """``load(path)`` of ``data`` either returns or raises a MomaError naming the file."""
    from moma.errors import MomaError

    path = _scratch() / name
    path.write_bytes(data)
    try:
        return load(path)
    except MomaError as err:
        assert str(path) in str(err), err
        assert "\n" not in str(err), err  # one line
        return None


def _stored(data: bytes) -> bytes:
    """The same zip with every member stored: flips reach the members' bytes."""
    import zipfile

    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info))
    return out.getvalue()


def _learner_bytes() -> bytes:
    from moma.algorithms.bc import BC

    trajs = [Trajectory(obs=np.random.default_rng(i).normal(size=(5, 3)).astype(np.float32), acts=np.zeros((4, 1)),
                        truncated=True) for i in range(2)]
    cfg = BC.Config(steps=2, log_every=1, progress=False, hidden=(4,))
    path = BC("Pendulum-v1", demos=Dataset(trajs, env_id="Pendulum-v1"), config=cfg, seed=0).learn(2).save(_scratch() / "bc.zip")
    return path.read_bytes()


def _policy_bytes() -> bytes:
    import gymnasium as gym

    from moma.policies import MomaPolicy

    return MomaPolicy(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-2, 2, (1,)), hidden=(4,)).save(_scratch() / "p.zip").read_bytes()


def _record_bytes() -> bytes:
    import json

    from moma.training.record import make_record

    record = make_record(run_id="bc-Pendulum-v1-s0-00000000", algorithm="bc", env="Pendulum-v1", seed=0, config={"lr": 0.001},
                         evals=[{"step": 10, "mean": -1.0, "se": 0.1, "returns": [-1.0]}], final={"final_return": -1.0},
                         wall_s=1.0, started="2026-01-01T00:00:00", resumed=False)
    return json.dumps(record).encode()


def _load_learner(path):
    from moma.training.learner import Learner

    return Learner.load(path)


def _load_policy(path):
    from moma.policies import load_policy

    return load_policy(path)


def _load_state(path):
    from moma.training.state import load_state

    return load_state(path)


def _read_record(path):
    from moma.training.record import read_record

    return read_record(path)


_OTHERS = {}


def _other(kind: str) -> tuple:
    if kind not in _OTHERS:
        if kind == "learner":
            _OTHERS[kind] = (_stored(_learner_bytes()), _load_learner, "bc.zip")
        elif kind == "policy":
            _OTHERS[kind] = (_policy_bytes(), _load_policy, "policy.zip")
        elif kind == "state":
            from moma.training.state import state_bytes

            state = {"step": 3, "w": np.arange(6, dtype=np.float32).reshape(2, 3), "rng": np.random.default_rng(0).bit_generator.state}
            _OTHERS[kind] = (state_bytes(state), _load_state, "checkpoint.pt")
        else:
            _OTHERS[kind] = (_record_bytes(), _read_record, "record.json")
    return _OTHERS[kind]


KINDS = ["learner", "policy", "state", "record"]
FEW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", KINDS)
@FEW
@given(flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=6))
def test_other_files_under_byte_flips(kind, flips):
    valid, load, name = _other(kind)
    data = bytearray(valid)
    for where, xor in flips:
        data[int(where * len(data))] ^= xor
    _refused_or_loaded(load, bytes(data), name)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", KINDS)
@FEW
@given(keep=st.floats(0, 1, exclude_max=True))
def test_other_files_truncated(kind, keep):
    valid, load, name = _other(kind)
    assert _refused_or_loaded(load, valid[: int(keep * len(valid))], name) is None


_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
                     lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
                     max_leaves=8)


@pytest.mark.timeout(60)
@FEW
@given(field=st.sampled_from(["run_id", "algorithm", "env", "seed", "config", "evals", "final", "budget", "data"]), value=_json)
def test_record_fields_replaced(field, value):
    import json

    record = json.loads(_other("record")[0])
    record[field] = value
    _refused_or_loaded(_read_record, json.dumps(record).encode(), "record.json")


@pytest.mark.timeout(60)
@FEW
@given(field=st.sampled_from(["format", "format_version", "learner", "name", "env_id", "seed", "config", "expert", "expert_object"]),
       value=_json)
def test_learner_json_fields_replaced(field, value):
    import json
    import zipfile

    valid, load, name = _other("learner")
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(valid)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            content = src.read(info)
            if info.filename == "learner.json":
                meta = json.loads(content)
                meta[field] = value
                content = json.dumps(meta).encode()
            dst.writestr(info.filename, content)
    _refused_or_loaded(load, out.getvalue(), name)
