"""Training experts with Stable-Baselines3: progress bar, periodic checkpoints, resume, final model.

Layout of ``out_dir``::

    checkpoints/expert_<steps>_steps.zip   (+ the replay buffer for off-policy learners)
    checkpoints/digests.json               SHA-256 of every checkpoint file, recorded as it is written
    expert.zip                             the final SB3 model
    expert.json                            env, preset, steps, seed, evaluation of the final model
    tb/                                    TensorBoard logs

Running again with the same ``out_dir`` resumes from the newest checkpoint (``resume=True``).
SB3 unpickles checkpoints when it loads them, which can run code, so a resume loads only files
whose SHA-256 ``digests.json`` lists (moma's own, read once and loaded from memory), unless
``trusted=True`` (CLI ``--trusted``). A newer checkpoint that is not listed (a kill between SB3's
save and the record) is passed over, with a warning, for the newest one that is.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

from moma.errors import ConfigError, DataError
from moma.experts.presets import PRESETS, ExpertPreset, preset_for
from moma.experts.sb3 import SB3Expert
from moma.files import read_all, sha256_hex
from moma.io import atomic_write_json

_CKPT = re.compile(r"expert_(\d+)_steps\.zip$")
DIGESTS = "digests.json"


def _checkpoint_files(out_dir: Path) -> list[tuple[int, Path]]:
    """(steps, path) of the model checkpoints in ``out_dir``, newest first."""
    found = []
    for path in (out_dir / "checkpoints").glob("expert_*_steps.zip"):
        match = _CKPT.search(path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found, reverse=True)


def latest_checkpoint(out_dir: Path) -> tuple[Path, int] | None:
    found = _checkpoint_files(out_dir)
    return (found[0][1], found[0][0]) if found else None


def _buffer_of(checkpoint: Path, steps: int) -> Path:
    return checkpoint.with_name(f"expert_replay_buffer_{steps}_steps.pkl")


def _recorded(folder: Path) -> dict[str, str]:
    """File name -> SHA-256 of the checkpoints moma wrote in ``folder`` (empty when unreadable)."""
    try:
        digests = json.loads((folder / DIGESTS).read_text(encoding="utf-8"))["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {str(k): str(v) for k, v in digests.items()} if isinstance(digests, dict) else {}


def _record(folder: Path, paths: list[Path]) -> None:
    digests = _recorded(folder)
    for path in paths:
        with open(path, "rb") as handle:  # in chunks: a replay buffer can be gigabytes
            digests[path.name] = hashlib.file_digest(handle, "sha256").hexdigest()
    atomic_write_json(folder / DIGESTS, {"written_by": "moma.experts.train", "sha256": digests})


_NOT_OURS = "not written by moma's expert training (its SHA-256 is not in {digests}); remove it or pass --trusted (trusted=True)"


def _verified(path: Path, digests: dict[str, str]) -> bytes:
    """The file's bytes when ``digests`` lists them; a ``DataError`` naming the file otherwise."""
    if path.name not in digests:
        raise DataError(f"{path}: " + _NOT_OURS.format(digests=path.parent / DIGESTS))
    data = read_all(path, "checkpoint")
    if sha256_hex(data) != digests[path.name]:
        raise DataError(f"{path}: changed since moma's expert training wrote it (its SHA-256 is not the one in "
                        f"{path.parent / DIGESTS}); remove it or pass --trusted (trusted=True)")
    return data


def _resume_files(out_dir: Path, trusted: bool) -> tuple[int, object, object | None] | None:
    """(steps, model file, replay buffer file or None) of the checkpoint to resume from: the newest
    one moma recorded (files are bytes, checked, unless ``trusted``), or None when there is none."""
    found = _checkpoint_files(out_dir)
    if not found:
        return None
    if trusted:
        steps, path = found[0]
        buffer = _buffer_of(path, steps)
        return steps, path, buffer if buffer.exists() else None
    digests = _recorded(out_dir / "checkpoints")
    usable = [(steps, path) for steps, path in found if path.name in digests]
    if not usable:
        raise DataError(f"{found[0][1]}: " + _NOT_OURS.format(digests=out_dir / "checkpoints" / DIGESTS))
    steps, path = usable[0]
    newer = [p.name for n, p in found if n > steps]
    if newer:
        warnings.warn(f"{out_dir / 'checkpoints'}: passing over {', '.join(newer)} (not written by moma's expert "
                      f"training, or cut short before its SHA-256 was recorded); resuming from {path.name}", stacklevel=3)
    buffer = _buffer_of(path, steps)
    model = io.BytesIO(_verified(path, digests))
    return steps, model, io.BytesIO(_verified(buffer, digests)) if buffer.exists() else None


def _checkpoints(**kwargs):
    """SB3's ``CheckpointCallback``, recording each checkpoint's SHA-256 once it is written."""
    from stable_baselines3.common.callbacks import CheckpointCallback

    class RecordingCheckpoints(CheckpointCallback):
        def _on_step(self) -> bool:
            saves = self.n_calls % self.save_freq == 0
            keep_going = super()._on_step()
            if saves:
                model = Path(self._checkpoint_path(extension="zip"))
                buffer = Path(self._checkpoint_path("replay_buffer_", extension="pkl"))
                _record(Path(self.save_path), [model] + ([buffer] if buffer.exists() else []))
            return keep_going

    return RecordingCheckpoints(**kwargs)


def train_expert(
    env: Any,
    out_dir: str | Path,
    preset: str | ExpertPreset | None = None,
    total_timesteps: int | None = None,
    seed: int = 0,
    resume: bool = True,
    checkpoint_every: int = 50_000,
    progress_bar: bool = True,
    eval_episodes: int = 10,
    verbose: int = 0,
    trusted: bool = False,
    device: Any = "cpu",
) -> SB3Expert:
    """Train (or resume training) an SB3 expert; returns it. See the module docstring for files.

    env: an id, or a factory (or, for a preset with one env, a ``gymnasium.Env`` instance): see
    ``moma.envs.as_env_source``; its preset is the id's. device: ``"auto"``, ``"cpu"`` or
    ``"cuda"`` (``moma.nets.resolve_device``); the checkpoints do not depend on it.
    trusted: resume from checkpoints in ``out_dir`` that moma did not record writing (SB3 unpickles
    them, which can run code: only for files you trust).
    """
    from moma.nets import resolve_device

    device = resolve_device(device, "expert training")  # before SB3 is imported: a bad device fails fast
    import stable_baselines3 as sb3
    from stable_baselines3.common.env_util import make_vec_env

    from moma.envs import as_env_source, register_moma_envs
    from moma.evaluation import evaluate

    register_moma_envs()
    env_id = as_env_source(env)
    out_dir = Path(out_dir)
    if preset is None:
        preset = preset_for(env_id)
    elif isinstance(preset, str):
        if preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
        preset = PRESETS[preset]
    if total_timesteps is not None:
        preset = replace(preset, total_timesteps=int(total_timesteps))
    algo_cls = getattr(sb3, preset.algo)
    if preset.n_envs > 1:
        env_id.need_copies("expert training", f"its preset {preset.name!r} runs {preset.n_envs} envs")
    env = make_vec_env(str(env_id) if env_id.kind == "id" and not env_id.kwargs else env_id.make, n_envs=preset.n_envs, seed=seed)
    save_freq = max(1, checkpoint_every // preset.n_envs)
    checkpoint = _checkpoints(
        save_freq=save_freq,
        save_path=str(out_dir / "checkpoints"),
        name_prefix="expert",
        save_replay_buffer=preset.algo in ("SAC", "DQN", "TD3"),
    )
    found = _resume_files(out_dir, trusted) if resume else None
    if found is not None:
        done, saved, buffer = found
        model = algo_cls.load(saved, env=env, device=device)
        if buffer is not None:
            model.load_replay_buffer(buffer)
    else:
        done = 0
        model = algo_cls(
            "MlpPolicy", env, seed=seed, verbose=verbose, device=device, tensorboard_log=str(out_dir / "tb"), **preset.kwargs
        )
    remaining = preset.total_timesteps - done
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=checkpoint,
            progress_bar=progress_bar,
            reset_num_timesteps=found is None,
            tb_log_name="expert",
        )
    model.save(out_dir / "expert.zip")  # SB3 writes the zip in one go; expert.json marks completion
    expert = SB3Expert(model, name=f"{preset.name}:{env_id}")
    result = evaluate(expert, env_id, n_episodes=eval_episodes) if eval_episodes else None
    atomic_write_json(
        out_dir / "expert.json",
        {
            "env_id": str(env_id),
            "preset": preset.name,
            "algo": preset.algo,
            "total_timesteps": preset.total_timesteps,
            "seed": seed,
            "evaluation": None if result is None else result.to_dict(),
        },
    )
    env.close()
    return expert
