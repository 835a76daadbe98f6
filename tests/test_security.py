"""Nothing pickle-based runs without the opt-in (issue 16).

Each crafted file below would create a marker file if it were unpickled (``__reduce__`` calling
``open(marker, "w")``). moma must refuse it, or read it without unpickling, and the marker must
not appear; the error names the file and says why (the opt-in, or not the released file).
"""

import base64
import io
import json
import pickle
import zipfile

import numpy as np
import pytest

from moma.errors import DataError


class WritesMarker:
    """Unpickling this calls open(path, "w"): the stand-in for a payload."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PWNED"
    yield path
    assert not path.exists(), "a crafted file ran its code"


def _evil_paper_demos(path, marker):
    arrays = {"env": np.array("HalfCheetahBulletEnv-v0"), "num_trajs": np.array(1), "0": np.array(WritesMarker(marker), dtype=object)}
    np.savez(path, **arrays)
    return path


def test_the_crafted_payload_is_live(tmp_path):
    """The check behind every test here: opting in does run the payload."""
    from moma.data import load_demos

    path = _evil_paper_demos(tmp_path / "demos.npz", tmp_path / "live")
    with pytest.raises(DataError):
        load_demos(path, trusted=True)  # the payload runs, then the entry is not a dict
    assert (tmp_path / "live").exists()


def test_pickled_demos_need_the_opt_in(tmp_path, marker):
    from moma.data import load_demos

    path = _evil_paper_demos(tmp_path / "demos.npz", marker)
    with pytest.raises(DataError, match=r"demos.npz: this is the paper's demonstration format, which stores pickled Python objects; unpickling can run arbitrary code.*trusted=True \(CLI: --trusted\)"):
        load_demos(path)
    np.savez(tmp_path / "moma-like.npz", __moma_format__=np.array("moma-demos"), format_version=np.array(1), obs=np.array([WritesMarker(marker)], dtype=object))
    with pytest.raises(DataError, match=r"moma-like.npz: field 'header' is missing|field 'obs': expected an array of numbers"):
        load_demos(tmp_path / "moma-like.npz")


def test_reproduce_unpickles_only_the_released_demos(tmp_path, marker, monkeypatch):
    """A demos.npz at shared/data/paper-experts that is not the authors' is refused, whatever
    folder it is found in: the figures' runs pin the release's SHA-256."""
    from moma.algorithms.offline import load_data
    from moma.experiments import figures, get_figure

    fake = tmp_path / "shared" / "data" / "paper-experts" / "HalfCheetahBulletEnv-v0"
    fake.mkdir(parents=True)
    _evil_paper_demos(fake / "demos.npz", marker)
    monkeypatch.setattr(figures, "PAPER_DATA", str(tmp_path / "shared" / "data" / "paper-experts"))
    specs = [s for s in get_figure("offline").runs("quick") if s.env == "HalfCheetahBulletEnv-v0"]
    assert specs and all(s.data == str(fake / "demos.npz") for s in specs)
    assert all(isinstance(s.trusted, str) and s.trusted.startswith("sha256:") for s in specs)
    for spec in specs[:1]:
        with pytest.raises(DataError, match=r"HalfCheetahBulletEnv-v0/demos.npz: not the paper's released file: its SHA-256 is .*pinned in moma/experts/paper_digests.json.*trusted=True"):
            load_data(spec.data, spec.env, spec.n_trajectories, trusted=spec.trusted)
    for name in ("online", "adril-sampling"):
        assert all(s.trusted.startswith("sha256:") for s in get_figure(name).runs("quick") if s.data)


def test_the_released_demos_match_their_pins(paper_dir):
    from moma.data import load_demos
    from moma.paths import released_pin

    d = load_demos(paper_dir / "CartPole-v1" / "demos.npz", trusted=released_pin("CartPole-v1/demos.npz"))
    assert len(d) == 10
    with pytest.raises(DataError, match=r"CartPole-v1/demos.npz: not the paper's released file"):
        load_demos(paper_dir / "CartPole-v1" / "demos.npz", trusted=released_pin("AntBulletEnv-v0/demos.npz"))


def _sb3_zip_with_payloads(tmp_path, marker, edit=None):
    """A real SB3 PPO zip whose every pickled entry of ``data`` is replaced by the payload."""
    from stable_baselines3 import PPO

    path = tmp_path / "model.zip"
    PPO("MlpPolicy", "CartPole-v1", device="cpu", seed=0).save(path)
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    data = json.loads(members["data"])
    payload = base64.b64encode(pickle.dumps(WritesMarker(marker))).decode()
    for entry in data.values():
        if isinstance(entry, dict) and ":serialized:" in entry:
            entry[":serialized:"] = payload
    if edit:
        edit(data)
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, content in members.items():
            zf.writestr(name, content)
    return path


def test_sb3_zips_are_read_without_unpickling(tmp_path, marker):
    from moma.experts import load_expert

    path = _sb3_zip_with_payloads(tmp_path, marker)
    expert = load_expert(path, "CartPole-v1")  # rebuilt from the readable parts: the payloads stay unread
    assert expert.act(np.zeros((3, 4), dtype=np.float32)).shape == (3,)

    def unknown_class(data):
        data["policy_class"]["__module__"] = "evil.policies"

    path = _sb3_zip_with_payloads(tmp_path, marker, unknown_class)
    with pytest.raises(DataError, match=r"model.zip: its policy class is evil.policies.ActorCriticPolicy, not one of SB3's MLP policies.*SB3's loader would unpickle parts of this file, which can run arbitrary code.*trusted=True \(CLI: --trusted\)"):
        load_expert(path, "CartPole-v1")


def test_the_cli_refuses_such_a_zip_in_one_line(tmp_path, marker, capsys):
    from moma.cli import main

    def unknown_class(data):
        data["policy_class"]["__module__"] = "evil.policies"

    path = _sb3_zip_with_payloads(tmp_path, marker, unknown_class)
    assert main(["expert", "evaluate", str(path), "--env", "CartPole-v1", "--episodes", "1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("moma: error: DataError") and "model.zip" in err and "--trusted" in err and "Traceback" not in err
    assert main(["demos", "collect", "--expert", str(path), "--env", "CartPole-v1", "--n", "1", "--out", str(tmp_path / "d.npz")]) == 1
    assert "--trusted" in capsys.readouterr().err


def _zip_with(path, members):
    with zipfile.ZipFile(path, "w") as zf:
        for name, content in members.items():
            zf.writestr(name, content)
    return path


def _pickled_weights(marker) -> bytes:
    import torch

    buffer = io.BytesIO()
    torch.save({"actor.mu.0.weight": WritesMarker(marker)}, buffer)  # torch.save pickles the object
    return buffer.getvalue()


def test_weights_are_loaded_without_unpickling(tmp_path, marker):
    from moma.experts import load_expert
    from moma.experts.paper import load_paper_expert
    from moma.policies import MomaPolicy, load_policy

    paper = _zip_with(tmp_path / "paper.zip", {"policy.pth": _pickled_weights(marker)})
    with pytest.raises(DataError, match=r"paper.zip: member 'policy.pth' is not a plain state dict of tensors"):
        load_paper_expert(paper)
    with pytest.raises(DataError, match=r"paper.zip: member 'policy.pth' is not a plain state dict"):
        load_expert(paper)

    import gymnasium as gym

    policy_zip = MomaPolicy(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Discrete(2)).save(tmp_path / "policy.zip")
    with zipfile.ZipFile(policy_zip) as zf:
        config = zf.read("policy.json")
    _zip_with(policy_zip, {"policy.json": config, "weights.pt": _pickled_weights(marker)})
    with pytest.raises(DataError, match=r"policy.zip: member 'weights.pt' is not a plain state dict of tensors"):
        load_policy(policy_zip)

    sb3_zip = _sb3_zip_with_payloads(tmp_path, marker)
    with zipfile.ZipFile(sb3_zip) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    members["policy.pth"] = _pickled_weights(marker)
    _zip_with(sb3_zip, members)
    with pytest.raises(DataError, match=r"model.zip: member 'policy.pth' is not a plain state dict"):
        load_expert(sb3_zip, "CartPole-v1")


def test_a_learner_zip_with_pickled_demos_is_refused_naming_the_zip(tmp_path, marker):
    """A saved learner whose demos.npz is in the paper's pickled format: refused without
    unpickling, the error naming the zip (not a temporary file) and what to do; with the
    demonstrations given again it loads, the embedded ones unread."""
    from moma.algorithms.bc import BC
    from moma.data import Dataset, Trajectory

    rng = np.random.default_rng(0)
    demos = Dataset([Trajectory(obs=rng.normal(size=(6, 3)).astype(np.float32), acts=rng.uniform(-1, 1, (5, 1)), truncated=True)
                     for _ in range(2)], env_id="Pendulum-v1")
    saved = BC("Pendulum-v1", demos=demos, config=BC.Config(steps=2, log_every=1, progress=False, hidden=(4,)), seed=0).learn(2).save(tmp_path / "bc.zip")
    with zipfile.ZipFile(saved) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    members["demos.npz"] = _evil_paper_demos(tmp_path / "evil.npz", marker).read_bytes()
    _zip_with(saved, members)
    with pytest.raises(DataError, match=rf"^{saved}: demos.npz: this is the paper's demonstration format, which stores pickled Python objects; "
                                        r"a saved learner's demonstrations are in moma's format .*load\(path, demos=FILE\)$"):
        BC.load(saved)
    assert BC.load(saved, demos=demos).step == 2


def _pickled_state(marker) -> bytes:
    import torch

    buffer = io.BytesIO()
    torch.save({"step": 1, "payload": WritesMarker(marker)}, buffer)
    return buffer.getvalue()


def test_checkpoints_and_learner_state_are_loaded_without_unpickling(tmp_path, marker):
    from moma.algorithms.bc import BC
    from moma.data import Dataset, Trajectory
    from moma.training.state import load_state

    (tmp_path / "checkpoint.pt").write_bytes(_pickled_state(marker))
    with pytest.raises(DataError, match=r"checkpoint.pt: not a state file moma can load without running code.*moma never unpickles checkpoints"):
        load_state(tmp_path / "checkpoint.pt")
    rng = np.random.default_rng(0)
    demos = Dataset([Trajectory(obs=rng.normal(size=(6, 3)).astype(np.float32), acts=rng.uniform(-1, 1, (5, 1)), truncated=True)
                     for _ in range(2)], env_id="Pendulum-v1")
    saved = BC("Pendulum-v1", demos=demos, config=BC.Config(steps=2, log_every=1, progress=False, hidden=(4,)), seed=0).save(tmp_path / "bc.zip")
    with zipfile.ZipFile(saved) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    _zip_with(saved, {**members, "state.pt": _pickled_state(marker)})
    with pytest.raises(DataError, match=rf"^{saved}: state.pt: not a state file moma can load without running code"):
        BC.load(saved)


def test_a_run_record_is_read_within_its_bound(tmp_path):
    from moma.training.record import MAX_BYTES, read_record

    (tmp_path / "record.json").write_bytes(b"{" + b" " * (MAX_BYTES + 10) + b"}")
    with pytest.raises(DataError, match=rf"record.json: more than {MAX_BYTES} bytes, far more than a run record holds"):
        read_record(tmp_path)


def test_an_sb3_zip_whose_weights_inflate_past_the_cap_is_refused(tmp_path, marker, monkeypatch):
    """policy.pth deflated to inflate to 300 MB: refused before it is inflated, as every zip
    member moma reads (``moma.files.check_member_size``); ``check_zip_file`` is the same check for
    SB3's own loader."""
    from moma.experts import load_expert
    from moma.files import check_zip_file
    from tests.bombs import Member, write_zip

    path = _sb3_zip_with_payloads(tmp_path, marker)
    with zipfile.ZipFile(path) as zf:
        members = [Member(name, zf.read(name)) for name in zf.namelist() if name != "policy.pth"]
    write_zip(path, [*members, Member("policy.pth", b"", 300_000_000)])
    monkeypatch.setenv("MOMA_MAX_READ_BYTES", "100M")
    with pytest.raises(DataError, match=r"model.zip: member 'policy.pth' would need 0.30 GB.*MOMA_MAX_READ_BYTES"):
        load_expert(path, "CartPole-v1")
    with pytest.raises(DataError, match=r"model.zip: member 'policy.pth' would need 0.30 GB"):
        check_zip_file(path, "an SB3 model zip")
