"""Training experts with Stable-Baselines3: progress bar, periodic checkpoints, resume, final model.

Layout of ``out_dir``::

    checkpoints/expert_<steps>_steps.zip   (+ the replay buffer for off-policy learners)
    expert.zip                             the final SB3 model
    expert.json                            env, preset, steps, seed, evaluation of the final model
    tb/                                    TensorBoard logs

Running again with the same ``out_dir`` resumes from the newest checkpoint (``resume=True``).
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

from moma.errors import ConfigError
from moma.experts.presets import PRESETS, ExpertPreset, preset_for
from moma.experts.sb3 import SB3Expert
from moma.io import atomic_write_json

_CKPT = re.compile(r"expert_(\d+)_steps\.zip$")


def latest_checkpoint(out_dir: Path) -> tuple[Path, int] | None:
    found = []
    for path in (out_dir / "checkpoints").glob("expert_*_steps.zip"):
        match = _CKPT.search(path.name)
        if match:
            found.append((int(match.group(1)), path))
    if not found:
        return None
    steps, path = max(found)
    return path, steps


def train_expert(
    env_id: str,
    out_dir: str | Path,
    preset: str | ExpertPreset | None = None,
    total_timesteps: int | None = None,
    seed: int = 0,
    resume: bool = True,
    checkpoint_every: int = 50_000,
    progress_bar: bool = True,
    eval_episodes: int = 10,
    verbose: int = 0,
) -> SB3Expert:
    """Train (or resume training) an SB3 expert; returns it. See the module docstring for files."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.env_util import make_vec_env

    from moma.envs import register_moma_envs
    from moma.evaluation import evaluate

    register_moma_envs()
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
    env = make_vec_env(env_id, n_envs=preset.n_envs, seed=seed)
    save_freq = max(1, checkpoint_every // preset.n_envs)
    checkpoint = CheckpointCallback(
        save_freq=save_freq,
        save_path=str(out_dir / "checkpoints"),
        name_prefix="expert",
        save_replay_buffer=preset.algo in ("SAC", "DQN", "TD3"),
    )
    found = latest_checkpoint(out_dir) if resume else None
    if found is not None:
        path, done = found
        model = algo_cls.load(path, env=env, device="cpu")
        buffer = path.with_name(f"expert_replay_buffer_{done}_steps.pkl")
        if buffer.exists():
            model.load_replay_buffer(buffer)
    else:
        done = 0
        model = algo_cls(
            "MlpPolicy", env, seed=seed, verbose=verbose, device="cpu", tensorboard_log=str(out_dir / "tb"), **preset.kwargs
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
            "env_id": env_id,
            "preset": preset.name,
            "algo": preset.algo,
            "total_timesteps": preset.total_timesteps,
            "seed": seed,
            "evaluation": None if result is None else result.to_dict(),
        },
    )
    env.close()
    return expert
