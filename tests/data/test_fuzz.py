"""moma's demo format under random damage: every file either loads as a valid Dataset or raises
DataError (naming the file), never another exception and never a hang (issue 16)."""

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
