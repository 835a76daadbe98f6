"""Reading and writing demonstrations.

Formats:

- **moma** (``.npz``, no pickle): the trajectories concatenated field by field with their lengths,
  a format name and a version, metadata as one JSON string. Written atomically. Safe to load from
  anyone: no pickle, and every member's .npy header (dtype, shape, declared size) is checked
  against what the field must hold and what the file holds before its data is read.
- **paper** (the ``demos.npz`` files released with the paper): one pickled dict per trajectory.
  Unpickling can run arbitrary code, so loading needs ``trusted=True`` (``--trusted`` on the CLI),
  or ``trusted="sha256:..."``, which unpickles only the file with that digest (the paper's figures
  pin the authors' release this way, ``moma.paths.released_pin``).
  The files hold neither the final observation nor rewards; how each episode ended is inferred
  from the environment's time limit (shorter than the limit: terminated) and marked so in the
  trajectory's metadata.
- **minari** (optional extra, ``moma.data.minari_io``).

``load_demos(path)`` opens the file through ``moma.files.open_regular`` (no FIFOs, devices or link
loops), detects the format and raises ``DataError`` naming the file, the trajectory and the field
for anything it cannot use. What a file's arrays need in all, as their headers declare it, is
checked against what moma reads from one file (``moma.files.ReadBudget``: 2 GB unless
``MOMA_MAX_READ_BYTES`` says otherwise) before any of it is read; ``read_demos`` reads an opened
file or a zip member (a saved learner's ``demos.npz``) the same way.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from moma.data.dataset import Dataset
from moma.data.trajectory import Trajectory
from moma.errors import ConfigError, DataError
from moma.files import ZIP_ERRORS, ReadBudget, check_member_size, check_zip_budget, open_regular, open_zip, sha256_hex
from moma.io import atomic_save_npz

FORMAT_NAME = "moma-demos"
FORMAT_VERSION = 1
_FORMAT_KEY = "__moma_format__"

# The paper's files name environments of the old gym; these are today's equivalents.
PAPER_ENV_ALIASES = {"LunarLander-v2": "LunarLander-v3", "Pendulum-v0": "Pendulum-v1"}
# Time limits of the paper's environments, to tell a truncated episode from a terminated one.
TIME_LIMITS = {
    "HalfCheetahBulletEnv-v0": 1000,
    "AntBulletEnv-v0": 1000,
    "HopperBulletEnv-v0": 1000,
    "Walker2DBulletEnv-v0": 1000,
    "LunarLander-v3": 1000,
    "CartPole-v1": 500,
    "Pendulum-v1": 200,
}


def save_demos(dataset: Dataset, path: str | os.PathLike) -> Path:
    """Write ``dataset`` in moma's format, atomically. Returns the path."""
    path = Path(path)
    trajs = dataset.trajectories
    rewards = np.concatenate(
        [t.rewards if t.rewards is not None else np.full(len(t), np.nan) for t in trajs]
    )
    meta = [dict(t.meta) for t in trajs]
    header = {"env_id": dataset.env_id, "meta": dataset.meta}
    atomic_save_npz(
        path,
        **{
            _FORMAT_KEY: np.array(FORMAT_NAME),
            "format_version": np.array(FORMAT_VERSION),
            "header": np.array(json.dumps(header, default=_jsonable)),
            "obs": np.concatenate([t.obs for t in trajs]),
            "obs_lengths": np.array([len(t.obs) for t in trajs], dtype=np.int64),
            "acts": np.concatenate([t.acts for t in trajs]),
            "lengths": np.array([len(t) for t in trajs], dtype=np.int64),
            "rewards": rewards,
            "has_rewards": np.array([t.rewards is not None for t in trajs]),
            "terminated": np.array([t.terminated for t in trajs]),
            "truncated": np.array([t.truncated for t in trajs]),
            "meta": np.array(json.dumps(meta, default=_jsonable)),
        },
    )
    return path


def load_demos(
    path: str | os.PathLike, trusted: bool | str = False, env_id: str | None = None
) -> Dataset:
    """Load demonstrations from a moma or paper ``.npz`` file, or a Minari dataset.

    ``trusted=True`` allows the paper's pickle-based format. ``trusted="sha256:<hex>"`` allows it
    only for the file with that digest (``moma.paths.released_pin``: how the paper's figures name
    the authors' release, so that another file at the same path is refused). With ``env_id``,
    every trajectory is checked against that environment's observation and action spaces.
    """
    pin = _pinned_digest(trusted)
    path_str = str(path)
    if path_str.startswith("minari:"):
        from moma.data.minari_io import load_minari

        dataset = load_minari(path_str[len("minari:") :])
    else:
        path = Path(path)
        with open_regular(path, expected="a .npz file (or 'minari:<dataset id>')") as handle:
            dataset = read_demos(handle, path, trusted=trusted)
    if env_id is not None:
        from moma.envs import env_spaces

        observation_space, action_space = env_spaces(env_id)
        dataset.check_spaces(observation_space, action_space)
    return dataset


def read_demos(handle: BinaryIO, name: str | os.PathLike, trusted: bool | str = False, budget: ReadBudget | None = None,
               paper_refusal: str | None = None) -> Dataset:
    """Demonstrations from an opened, seekable ``.npz`` (a file, or a zip member read into memory),
    ``name`` naming it in errors and in the trajectories' ``source``. What the arrays need is
    charged to ``budget`` (a fresh ``moma.files.ReadBudget`` when not given) before they are read.
    ``paper_refusal``, when given, is why the paper's format cannot be read here (trusted or not)."""
    pin = _pinned_digest(trusted)
    path = Path(name) if not isinstance(name, Path) else name
    budget = ReadBudget(name) if budget is None else budget
    with open_zip(handle, name, "a .npz archive") as zf:
        members = {member[: -len(".npy")]: member for member in zf.namelist() if member.endswith(".npy")}
        if _FORMAT_KEY in members:
            return _read_moma(zf, members, path, budget)
        if "num_trajs" not in members:
            raise DataError(
                f"{name}: not a demonstration file: expected moma's format (key '{_FORMAT_KEY}') or the "
                f"paper's (key 'num_trajs'), found keys {sorted(members)[:8]}"
            )
        if paper_refusal is not None:
            raise DataError(f"{name}: this is the paper's demonstration format, which stores pickled Python objects; {paper_refusal}")
        if trusted is not True and pin is None:
            raise DataError(f"{name}: this is the paper's demonstration format, which stores pickled Python objects; {_HOW_TO_TRUST}")
        check_zip_budget(zf, name, budget)  # np.load inflates each member whole
    handle.seek(0)
    if trusted is not True:  # read whole, to be hashed
        budget.take(handle.seek(0, os.SEEK_END), "reading it whole")
        handle.seek(0)
    source = handle if trusted is True else io.BytesIO(_pinned_bytes(handle, path, pin))
    with _open_npz(source, path, allow_pickle=True) as archive:
        return _read_paper(archive, path)


def _pinned_digest(trusted: bool | str) -> str | None:
    if isinstance(trusted, bool):
        return None
    if isinstance(trusted, str) and re.fullmatch(r"sha256:[0-9a-f]{64}", trusted):
        return trusted[len("sha256:") :]
    raise ConfigError(f"trusted must be True, False or 'sha256:<64 hex digits>', got {trusted!r}")


_HOW_TO_TRUST = (
    "unpickling can run arbitrary code, so moma loads it only when you trust the file: pass trusted=True "
    "(CLI: --trusted), or convert it once with `moma demos convert --trusted` to moma's pickle-free format"
)


def _pinned_bytes(handle, path: Path, pin: str) -> bytes:
    """The file's bytes when their SHA-256 is ``pin``; they are read once, hashed and then loaded
    from memory, so the file cannot change between the check and the unpickling."""
    data = handle.read()
    digest = sha256_hex(data)
    if digest != pin:
        raise DataError(
            f"{path}: not the paper's released file: its SHA-256 is {digest[:16]}..., the release's is "
            f"{pin[:16]}... (pinned in moma/experts/paper_digests.json); it stores pickled Python objects and "
            + _HOW_TO_TRUST
        )
    return data


def _open_npz(source, path: Path, allow_pickle: bool):
    try:
        archive = np.load(source, allow_pickle=allow_pickle)
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: truncated or corrupt file, expected a .npz archive ({err})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise DataError(f"{path}: expected a .npz archive of named arrays, got a single array")
    return archive


def _read(archive, path: Path, key: str) -> np.ndarray:
    try:
        return archive[key]
    except KeyError:
        raise DataError(f"{path}: field '{key}' is missing") from None
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: field '{key}' is truncated or corrupt ({err})") from None


# What each field of moma's format holds: dtype kinds and number of dimensions (None: at least 1).
_FIELDS = {
    _FORMAT_KEY: ("U", 0),
    "format_version": ("iu", 0),
    "header": ("U", 0),
    "meta": ("U", 0),
    "obs": ("iuf", None),
    "obs_lengths": ("iu", 1),
    "acts": ("iuf", None),
    "lengths": ("iu", 1),
    "rewards": ("f", 1),
    "has_rewards": ("b", 1),
    "terminated": ("b", 1),
    "truncated": ("b", 1),
}
_KIND_NAMES = {"U": "strings", "iu": "integers", "iuf": "numbers", "f": "floats", "b": "booleans"}


def _expected(kinds: str, ndim: int | None) -> str:
    if ndim == 0:
        return "a string" if kinds == "U" else "an integer scalar"
    if ndim == 1:
        return f"a 1-d array of {_KIND_NAMES[kinds]}"
    return f"an array of {_KIND_NAMES[kinds]} with at least one dimension"


@dataclass(frozen=True)
class _Declared:
    """A field's .npy header, read and checked before its data is."""

    name: str
    info: zipfile.ZipInfo
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran: bool
    offset: int


def _declared(zf: zipfile.ZipFile, members: dict[str, str], path: Path, name: str, budget: ReadBudget) -> _Declared:
    """Parse a field's header and check its type and shape, and that the size it declares is the
    size the member holds (which ``check_member_size`` ties to the file's), allocating nothing;
    what reading it will allocate is charged to ``budget`` (a JSON text, what parsing it takes too)."""
    if name not in members:
        raise DataError(f"{path}: field '{name}' is missing")
    info = check_member_size(zf, path, members[name], budget=budget)
    if name in _JSON_FIELDS:
        budget.take(info.file_size * (_JSON_EXPANSION - 1), f"parsing field '{name}' (JSON)")
    kinds, ndim = _FIELDS[name]
    try:
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            offset = f.tell()
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: field '{name}' is truncated or corrupt ({err})") from None
    wrong_type = dtype.hasobject or dtype.kind not in kinds or dtype.fields is not None or dtype.subdtype is not None
    if wrong_type or (ndim is None and len(shape) < 1) or (ndim is not None and len(shape) != ndim):
        raise DataError(f"{path}: field '{name}': expected {_expected(kinds, ndim)}, got {dtype} of shape {shape}")
    declared = math.prod(shape) * dtype.itemsize
    if declared != info.file_size - offset:
        raise DataError(
            f"{path}: field '{name}': its header declares shape {shape} of {dtype} ({declared} bytes), "
            f"the file holds {info.file_size - offset} bytes for it"
        )
    return _Declared(name, info, tuple(shape), dtype, fortran, offset)


def _load(zf: zipfile.ZipFile, path: Path, field: _Declared) -> np.ndarray:
    nbytes = math.prod(field.shape) * field.dtype.itemsize
    try:
        with zf.open(field.info) as f:
            f.seek(field.offset)
            data = f.read(nbytes)
            f.read()  # to the end of the member, so that zipfile checks its CRC
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: field '{field.name}' is truncated or corrupt ({err})") from None
    if len(data) != nbytes:
        raise DataError(f"{path}: field '{field.name}' is truncated: {len(data)} of {nbytes} bytes")
    return np.frombuffer(data, dtype=field.dtype).reshape(field.shape, order="F" if field.fortran else "C")


def _load_rows(zf: zipfile.ZipFile, path: Path, field: _Declared, counts: list[int]) -> list[np.ndarray]:
    """The field's rows in consecutive blocks of ``counts`` rows (one per trajectory), each block
    read into bytes of its own: a trajectory then holds its own data, read once and never copied
    (``Trajectory`` keeps a read-only view of bytes as it is), and dropping trajectories frees
    theirs. A Fortran-ordered field is read whole and sliced."""
    if field.fortran:
        whole = _load(zf, path, field)
        ends = np.cumsum([0, *counts])
        return [whole[a:b] for a, b in zip(ends[:-1], ends[1:])]
    row_shape = field.shape[1:]
    row_bytes = math.prod(row_shape) * field.dtype.itemsize
    blocks = []
    try:
        with zf.open(field.info) as f:
            f.seek(field.offset)
            for count in counts:
                data = f.read(count * row_bytes)
                if len(data) != count * row_bytes:
                    raise DataError(f"{path}: field '{field.name}' is truncated: it ends inside trajectory {len(blocks)}")
                blocks.append(np.frombuffer(data, dtype=field.dtype).reshape((count, *row_shape)))
            f.read()  # to the end of the member, so that zipfile checks its CRC
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: field '{field.name}' is truncated or corrupt ({err})") from None
    return blocks


# Fields holding JSON text, and how many times its bytes (4 per character) parsing may take at
# most: an empty object, 3 characters with its comma (12 bytes), is a 64-byte dict.
_JSON_FIELDS = ("header", "meta")
_JSON_EXPANSION = 8


def _json_field(zf, path: Path, field: _Declared, expected: type):
    name = field.name
    text = str(_load(zf, path, field))
    try:
        value = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        raise DataError(f"{path}: field '{name}' is not valid JSON ({str(err)[:80]})") from None
    if not isinstance(value, expected):
        raise DataError(f"{path}: field '{name}': expected a JSON {_JSON_NAMES[expected]}, got {_json_type(value)}")
    return value


_JSON_NAMES = {dict: "object", list: "list"}


def _json_type(value) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(type(value), "a number")


def _read_moma(zf: zipfile.ZipFile, members: dict[str, str], path: Path, budget: ReadBudget) -> Dataset:
    fields = {key: _declared(zf, members, path, key, budget) for key in (_FORMAT_KEY, "format_version")}
    name = str(_load(zf, path, fields[_FORMAT_KEY]))
    if name != FORMAT_NAME:
        raise DataError(f"{path}: field '{_FORMAT_KEY}' is {name[:40]!r}, expected {FORMAT_NAME!r}")
    version = int(_load(zf, path, fields["format_version"]))
    if version != FORMAT_VERSION:
        raise DataError(
            f"{path}: field 'format_version' is {version}, this moma reads version {FORMAT_VERSION}"
            + (" (written by a newer moma: upgrade)" if version > FORMAT_VERSION else "")
        )
    # every other header before any data: what the data implies in all is charged before it is read
    fields.update((key, _declared(zf, members, path, key, budget)) for key in _FIELDS if key not in fields)
    header = _json_field(zf, path, fields["header"], dict)
    env_id, dataset_meta = header.get("env_id"), header.get("meta")
    if env_id is not None and not isinstance(env_id, str):
        raise DataError(f"{path}: field 'header': 'env_id' must be a string or null, got {_json_type(env_id)}")
    if dataset_meta is not None and not isinstance(dataset_meta, dict):
        raise DataError(f"{path}: field 'header': 'meta' must be an object or null, got {_json_type(dataset_meta)}")
    metas = _json_field(zf, path, fields["meta"], list)

    lengths = _load(zf, path, fields["lengths"]).astype(np.int64)
    n = len(lengths)
    if n == 0:
        raise DataError(f"{path}: field 'lengths' is empty: a dataset needs at least one trajectory")
    small = {key: _load(zf, path, fields[key]) for key in ("obs_lengths", "has_rewards", "terminated", "truncated")}
    small["meta"] = metas
    for key, arr in small.items():
        if len(arr) != n:
            raise DataError(f"{path}: field '{key}' has {len(arr)} entries for {n} trajectories")
    obs_len = small["obs_lengths"].astype(np.int64)
    big = {key: fields[key] for key in ("obs", "acts", "rewards")}
    if lengths.min() < 1:
        i = int(np.argmin(lengths))
        raise DataError(f"{path}, trajectory {i}: field 'lengths' is {int(lengths[i])}, expected at least 1 step")
    bad = np.flatnonzero((obs_len != lengths) & (obs_len != lengths + 1))
    if bad.size:
        i = int(bad[0])
        raise DataError(
            f"{path}, trajectory {i}: field 'obs_lengths' is {int(obs_len[i])}, expected "
            f"{int(lengths[i])} or {int(lengths[i]) + 1} for {int(lengths[i])} steps"
        )
    # Python integers: a sum of int64 lengths could wrap around and match a small array
    steps, n_obs = sum(int(x) for x in lengths), sum(int(x) for x in obs_len)
    for key, total in (("obs", n_obs), ("acts", steps), ("rewards", steps)):
        if big[key].shape[0] != total:
            raise DataError(f"{path}: field '{key}' has {big[key].shape[0]} rows, the lengths say {total}")
    has_rewards, terminated, truncated = small["has_rewards"], small["terminated"], small["truncated"]
    for i in range(n):
        if not isinstance(metas[i], dict):
            raise DataError(f"{path}, trajectory {i}: field 'meta': expected a JSON object, got {_json_type(metas[i])}")
    if env_id is not None:
        _warn_if_unknown(env_id, path)
    obs = _load_rows(zf, path, big["obs"], [int(x) for x in obs_len])
    acts = _load_rows(zf, path, big["acts"], [int(x) for x in lengths])
    rewards = _load_rows(zf, path, big["rewards"], [int(x) for x in lengths])
    trajs = []
    for i in range(n):
        meta = dict(metas[i])
        meta["source"], meta["index"] = str(path), i
        trajs.append(
            Trajectory(
                obs=obs[i],
                acts=acts[i],
                rewards=rewards[i] if has_rewards[i] else None,
                terminated=bool(terminated[i]),
                truncated=bool(truncated[i]),
                meta=meta,
            )
        )
    return Dataset(trajs, source=str(path), env_id=env_id, meta=dataset_meta or {})


def _warn_if_unknown(env_id: str, path: Path) -> None:
    """A header may name an environment this machine does not have: say so, but load the data."""
    import gymnasium as gym

    from moma.envs import env_info, register_moma_envs

    if env_info(env_id) is not None:
        return
    register_moma_envs()
    if env_id not in gym.registry:
        warnings.warn(
            f"{path}: field 'header' names env_id {env_id!r}, which neither moma nor Gymnasium knows; "
            "the demonstrations load, but cannot be checked against it or rolled out in it",
            UserWarning,
            stacklevel=4,  # the caller of load_demos
        )


def _read_paper(archive, path: Path) -> Dataset:
    try:
        n = int(_read(archive, path, "num_trajs"))
        raw_env = str(_read(archive, path, "env"))
    except (TypeError, ValueError) as err:
        raise DataError(f"{path}: fields 'num_trajs' and 'env' must be a number and a name ({err})") from None
    if n < 1:
        raise DataError(f"{path}: field 'num_trajs' is {n}, expected at least 1")
    env_id = PAPER_ENV_ALIASES.get(raw_env, raw_env)
    limit = TIME_LIMITS.get(env_id)
    meta = {"format": "paper", "env_in_file": raw_env}
    for key in ("mean_reward", "std_reward"):
        if key in archive.files:
            meta[key] = float(_read(archive, path, key))
    trajs = []
    for i in range(n):
        entry = _read(archive, path, str(i))
        item = entry.item() if isinstance(entry, np.ndarray) and entry.dtype == object and entry.ndim == 0 else entry
        if not isinstance(item, dict) or "states" not in item or "actions" not in item:
            raise DataError(f"{path}, trajectory {i}: expected a dict with 'states' and 'actions', got {type(item).__name__}")
        states, actions = np.asarray(item["states"]), np.asarray(item["actions"])
        length = len(actions)
        ending_known = limit is not None
        trajs.append(
            Trajectory(
                obs=states,
                acts=actions,
                terminated=ending_known and length < limit,
                truncated=ending_known and length >= limit,
                meta={"source": str(path), "index": i, "ending": "inferred from the time limit" if ending_known else "unknown"},
            )
        )
    return Dataset(trajs, source=str(path), env_id=env_id, meta=meta)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
