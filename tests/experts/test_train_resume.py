"""``moma expert train`` resumes only from checkpoints it wrote (issue 16).

SB3 unpickles a checkpoint when it loads one, so a resume reads only files whose SHA-256 moma
recorded in checkpoints/digests.json as it wrote them; anything else in the user-given folder is
refused, naming the file, unless trusted.
"""

from __future__ import annotations

import json
import shutil

import pytest

from moma.errors import DataError
from moma.experts.presets import ExpertPreset
from moma.experts.train import DIGESTS, latest_checkpoint, train_expert

from ..test_security import _sb3_zip_with_payloads, marker  # noqa: F401  (a crafted SB3 zip; its marker fixture)

# A tiny off-policy preset: its checkpoints come with a replay buffer.
SAC_TINY = ExpertPreset("sac-tiny", "SAC", dict(learning_starts=50, batch_size=32, buffer_size=1_000,
                                                policy_kwargs=dict(net_arch=[16, 16])), total_timesteps=200)


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_checkpoints_are_recorded_and_a_resume_checks_them(cartpole_expert_dir, tmp_path):
    digests = json.loads((cartpole_expert_dir / "checkpoints" / DIGESTS).read_text())["sha256"]
    saved = sorted(p.name for p in (cartpole_expert_dir / "checkpoints").glob("expert_*_steps.zip"))
    assert saved and sorted(digests) == saved
    out = _copy(cartpole_expert_dir, tmp_path / "resumed")
    expert = train_expert("CartPole-v1", out, total_timesteps=3072, progress_bar=False, eval_episodes=0, checkpoint_every=1024)
    assert expert.model._num_timesteps_at_start == 2048 and expert.model.num_timesteps >= 3072  # resumed
    assert latest_checkpoint(out)[0].name in json.loads((out / "checkpoints" / DIGESTS).read_text())["sha256"]


def test_a_checkpoint_moma_did_not_write_is_refused(cartpole_expert_dir, tmp_path, marker):
    out = _copy(cartpole_expert_dir, tmp_path / "planted")
    (out / "checkpoints" / DIGESTS).unlink()  # a folder from elsewhere: nothing recorded
    planted = out / "checkpoints" / "expert_999999_steps.zip"
    shutil.move(_sb3_zip_with_payloads(tmp_path, marker), planted)
    for path in (out / "checkpoints").glob("expert_*_steps.zip"):
        if path != planted:
            path.unlink()
    with pytest.raises(DataError, match=r"expert_999999_steps.zip: not written by moma's expert training .*digests.json\); remove it or pass --trusted"):
        train_expert("CartPole-v1", out, total_timesteps=3072, progress_bar=False, eval_episodes=0, checkpoint_every=1024)


def test_a_newer_unrecorded_checkpoint_is_passed_over(cartpole_expert_dir, tmp_path, marker):
    out = _copy(cartpole_expert_dir, tmp_path / "planted")
    planted = out / "checkpoints" / "expert_999999_steps.zip"
    shutil.move(_sb3_zip_with_payloads(tmp_path, marker), planted)
    with pytest.warns(UserWarning, match=r"passing over expert_999999_steps.zip .*resuming from expert_2048_steps.zip"):
        expert = train_expert("CartPole-v1", out, total_timesteps=3072, progress_bar=False, eval_episodes=0, checkpoint_every=1024)
    assert expert.model._num_timesteps_at_start == 2048 and expert.model.num_timesteps >= 3072


def test_a_changed_checkpoint_or_buffer_is_refused_unless_trusted(tmp_path):
    out = tmp_path / "sac"
    train_expert("Pendulum-v1", out, preset=SAC_TINY, progress_bar=False, eval_episodes=0, checkpoint_every=100)
    digests = json.loads((out / "checkpoints" / DIGESTS).read_text())["sha256"]
    assert {"expert_200_steps.zip", "expert_replay_buffer_200_steps.pkl"} <= set(digests)
    buffer = out / "checkpoints" / "expert_replay_buffer_200_steps.pkl"
    buffer.write_bytes(buffer.read_bytes() + b"\0")
    longer = dict(preset=SAC_TINY, total_timesteps=300, progress_bar=False, eval_episodes=0, checkpoint_every=100)
    with pytest.raises(DataError, match=r"expert_replay_buffer_200_steps.pkl: changed since moma's expert training wrote it"):
        train_expert("Pendulum-v1", out, **longer)
    expert = train_expert("Pendulum-v1", out, trusted=True, **longer)  # the user vouches for it
    assert expert.model._num_timesteps_at_start == 200
    assert expert.model.replay_buffer.size() > 200  # the checkpoint's transitions, then 100 more


def test_the_cli_says_what_to_do_in_one_line(cartpole_expert_dir, tmp_path, capsys):
    from moma.cli import main

    out = _copy(cartpole_expert_dir, tmp_path / "elsewhere")
    (out / "checkpoints" / DIGESTS).unlink()
    cmd = ["expert", "train", "CartPole-v1", "--out", str(out), "--steps", "3072", "--checkpoint-every", "1024", "--no-progress"]
    assert main(cmd) == 1
    err = capsys.readouterr().err
    assert "not written by moma's expert training" in err and "remove it or pass --trusted" in err
    assert main(cmd + ["--trusted"]) == 0
