"""The hardening probe's bad inputs, built inside the project: each must stay refused, in one
line naming the file, with memory bounded, so that a change that reopens one fails here.

The bombs are valid files (``tests/bombs.py`` builds them in well under a second): a reader that
inflates them gets hundreds of megabytes of zeros. The CLI's refusal runs in a child process that
reports how far its peak memory (``ru_maxrss``) grew during the read; the others are measured
in this process with ``tracemalloc`` (which counts Python's and numpy's allocations).
"""

import contextlib
import json
import os
import subprocess
import sys
import textwrap
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.bombs import Member, demos_bomb, inflated_size, learner_json_bomb, write_zip

_CHILD = """
import resource, sys, json
from pathlib import Path
{imports}
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    {call}
    outcome = "accepted"
except Exception as err:
    outcome = f"{{type(err).__name__}}: {{err}}"
grew = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
print(json.dumps({{"outcome": outcome, "grew": grew}}))
"""


def _child(imports: str, call: str, tmp_path, max_read: str | None = None, timeout: int = 120) -> dict:
    import moma

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(moma.__file__).parents[1]), env.get("PYTHONPATH", "")])  # this moma, from any folder
    env.pop("MOMA_MAX_READ_BYTES", None)
    if max_read is not None:
        env["MOMA_MAX_READ_BYTES"] = max_read
    code = _CHILD.format(imports=textwrap.dedent(imports), call=call)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=timeout)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_bombs_are_valid_files(tmp_path):
    """What makes the probes below real: each bomb's members inflate, CRC and all, to their size."""
    small = write_zip(tmp_path / "small.zip", [Member("a.npy", b"x" * 10, 3 * (1 << 20) + 5, 7), Member("b", b"{}", 9, 32)])
    with zipfile.ZipFile(small) as zf:
        assert zf.testzip() is None
        assert zf.read("a.npy") == b"x" * 10 + bytes([7]) * (3 * (1 << 20) + 5) and zf.read("b") == b"{}" + b" " * 9
    bomb = demos_bomb(tmp_path / "bomb.npz")
    assert bomb.stat().st_size < 1_000_000 and inflated_size(bomb) > 640_000_000
    with zipfile.ZipFile(bomb) as zf:  # the small fields are what moma's format holds
        assert {i.filename for i in zf.infolist()} >= {"obs.npy", "acts.npy", "rewards.npy", "lengths.npy", "meta.npy"}


@contextlib.contextmanager
def _allocations():
    """Peak bytes allocated through Python's and numpy's allocators in the block (tracemalloc)."""
    tracemalloc.start()
    peak = [0]
    try:
        yield peak
    finally:
        peak[0] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()


@pytest.mark.timeout(120)
def test_a_demos_bomb_is_refused_before_it_inflates(tmp_path):
    """A 0.6 MB .npz whose members inflate to 20M steps of zeros (0.64 GB): with the cap below
    the total, ``moma demos inspect`` refuses it in one line naming the file, the total and the
    variable, before reading its data (every member alone is under the cap); its peak memory
    grows by nothing like the 0.64 GB (on main it reached 1.5 GB, and the file was accepted)."""
    bomb = demos_bomb(tmp_path / "bomb.npz")
    result = _child("import moma.cli, moma.data, moma.data.cli, io, contextlib",
                    f"""err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = moma.cli.main({["demos", "inspect", str(bomb)]!r})
    raise RuntimeError(f"{{rc}} " + err.getvalue())""", tmp_path, max_read="500M")
    first = result["outcome"].removeprefix("RuntimeError: ").splitlines()[0]
    assert first.startswith(f"1 moma: error: DataError: {bomb}: member ")
    assert "(0.64 GB for the file), more than moma reads from one file (0.50 GB)" in first and "MOMA_MAX_READ_BYTES=<bytes>" in first
    assert "Traceback (most recent" not in result["outcome"] and result["grew"] < 64 << 20, result  # nothing of the 0.64 GB was allocated


@pytest.mark.slow  # 15 s: moma train starts a run before it reads the demonstrations
@pytest.mark.timeout(120)
def test_moma_train_refuses_the_demos_bomb_alike(tmp_path, monkeypatch, capsys):
    from moma.cli import main

    bomb = demos_bomb(tmp_path / "bomb.npz")
    monkeypatch.setenv("MOMA_MAX_READ_BYTES", "500M")
    with _allocations() as peak:
        assert main(["train", "bc", "--env", "Pendulum-v1", "--demos", str(bomb), "--steps", "1", "--out", str(tmp_path / "run")]) == 1
    first = capsys.readouterr().err.splitlines()[0]
    assert first.startswith("moma: error: ") and f"DataError: {bomb}: member " in first and "(0.64 GB for the file)" in first
    assert peak[0] < 64 << 20


@pytest.mark.timeout(60)
def test_a_demos_bomb_over_the_default_cap_is_refused(tmp_path, monkeypatch):
    """With no variable set: 20M steps of 24 floats imply 2.24 GB, more than the default 2 GB."""
    from moma.data import load_demos
    from moma.errors import DataError

    monkeypatch.delenv("MOMA_MAX_READ_BYTES", raising=False)
    bomb = demos_bomb(tmp_path / "big.npz", obs_dim=24)
    with _allocations() as peak, pytest.raises(DataError) as err:
        load_demos(bomb)
    assert str(err.value).startswith(f"{bomb}: member ") and "more than moma reads from one file (2.00 GB)" in str(err.value)
    assert "\n" not in str(err.value) and peak[0] < 64 << 20


def _small_learner(tmp_path):
    from moma.algorithms.bc import BC
    from moma.data import Dataset, Trajectory, save_demos

    rng = np.random.default_rng(0)
    demos = Dataset([Trajectory(obs=rng.normal(size=(6, 3)).astype(np.float32), acts=rng.uniform(-1, 1, (5, 1)), truncated=True)
                     for _ in range(2)], env_id="Pendulum-v1")
    learner = BC("Pendulum-v1", demos=demos, config=BC.Config(steps=2, log_every=1, progress=False), seed=0).learn(2)
    return learner.save(tmp_path / "bc.zip")


@pytest.mark.timeout(60)
def test_a_learner_json_bomb_is_refused_before_it_inflates(tmp_path):
    """A learner zip whose learner.json inflates to 320 MB (valid JSON: trailing spaces); on
    main it loaded, taking 642 MB. learner.json has a fixed limit, whatever the variable says."""
    from moma.algorithms.bc import BC
    from moma.errors import DataError

    saved = _small_learner(tmp_path)
    bomb = learner_json_bomb(saved, tmp_path / "bomb.zip")
    assert bomb.stat().st_size < saved.stat().st_size + 1_000_000 and inflated_size(bomb) > 320_000_000
    with _allocations() as peak, pytest.raises(DataError) as err:
        BC.load(bomb)
    assert str(err.value).startswith(f"{bomb}: member 'learner.json' is 3200") and "expected at most 16777216" in str(err.value)
    assert peak[0] < 64 << 20


def _rezip(src, dst, replace: dict):
    """``src`` again with members replaced: bytes, or a ``Member``."""
    with zipfile.ZipFile(src) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    out = [replace[name] if isinstance(replace.get(name), Member) else Member(name, replace.get(name, data))
           for name, data in members.items()]
    out += [m for name, m in replace.items() if name not in members]
    return write_zip(dst, out)


def _torch_zip_bomb(n: int = 300_000_000) -> bytes:
    """torch's format, which torch.load inflates when its members are deflated, with a 300 MB member."""
    import io

    import torch

    buffer = io.BytesIO()
    torch.save({"w": torch.zeros(4)}, buffer)
    with zipfile.ZipFile(io.BytesIO(buffer.getvalue())) as zf:
        members = [Member(i.filename, zf.read(i)) for i in zf.infolist()]
    members.append(Member(members[0].name.split("/")[0] + "/padding", b"", n))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return write_zip(Path(tmp) / "t.zip", members).read_bytes()


@pytest.mark.timeout(60)
def test_bombs_inside_a_learner_zip_are_refused(tmp_path, monkeypatch):
    """state.pt whose torch zip inflates to 300 MB; an embedded demos.npz of 20M steps."""
    from moma.algorithms.bc import BC
    from moma.errors import DataError

    saved = _small_learner(tmp_path)
    bad_state = _rezip(saved, tmp_path / "state.zip", {"state.pt": _torch_zip_bomb()})
    bad_demos = _rezip(saved, tmp_path / "demos.zip", {"demos.npz": demos_bomb(tmp_path / "bomb.npz").read_bytes()})
    monkeypatch.setenv("MOMA_MAX_READ_BYTES", "200M")
    for path, where in ((bad_state, "state.pt: member '"), (bad_demos, "demos.npz: member '")):
        with _allocations() as peak, pytest.raises(DataError) as err:
            BC.load(path)
        assert str(err.value).startswith(f"{path}: {where}") and "MOMA_MAX_READ_BYTES" in str(err.value)
        assert peak[0] < 64 << 20


def test_torch_zips_are_checked_before_torch_inflates_them(tmp_path, monkeypatch):
    """policy.zip's weights.pt and a state file whose torch zip holds a deflated 300 MB member."""
    import gymnasium as gym

    from moma.errors import DataError
    from moma.policies import MomaPolicy, load_policy
    from moma.training.state import load_state

    monkeypatch.setenv("MOMA_MAX_READ_BYTES", "100M")
    bomb = _torch_zip_bomb()
    policy = MomaPolicy(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Discrete(2)).save(tmp_path / "policy.zip")
    _rezip(policy, tmp_path / "bad-policy.zip", {"weights.pt": bomb})
    with pytest.raises(DataError, match=r"bad-policy.zip: member 'weights.pt': member '.*/padding' would need 0.30 GB.*MOMA_MAX_READ_BYTES"):
        load_policy(tmp_path / "bad-policy.zip")
    (tmp_path / "checkpoint.pt").write_bytes(bomb)
    with pytest.raises(DataError, match=r"checkpoint.pt: member '.*/padding' would need 0.30 GB"):
        load_state(tmp_path / "checkpoint.pt")


def test_the_read_cap_is_named_and_checked(monkeypatch, tmp_path):
    from moma.errors import ConfigError
    from moma.files import DEFAULT_MAX_READ_BYTES, max_read_bytes, read_all

    monkeypatch.delenv("MOMA_MAX_READ_BYTES", raising=False)
    assert max_read_bytes() == DEFAULT_MAX_READ_BYTES == 2_000_000_000
    for text, value in (("4G", 4_000_000_000), ("1500", 1500), ("2.5M", 2_500_000), ("10kb", 10_000)):
        monkeypatch.setenv("MOMA_MAX_READ_BYTES", text)
        assert max_read_bytes() == value
    for bad in ("0", "-5", "lots", "G"):
        monkeypatch.setenv("MOMA_MAX_READ_BYTES", bad)
        with pytest.raises(ConfigError, match=rf"MOMA_MAX_READ_BYTES='{bad}': expected a positive number of bytes"):
            max_read_bytes()
    monkeypatch.setenv("MOMA_MAX_READ_BYTES", "10")
    (tmp_path / "f").write_bytes(b"x" * 11)
    from moma.errors import DataError

    with pytest.raises(DataError, match=r"f: reading it whole would need 11 bytes, more than moma reads from one file \(10 bytes\)"):
        read_all(tmp_path / "f")
    (tmp_path / "f").write_bytes(b"x" * 10)
    assert read_all(tmp_path / "f") == b"x" * 10
