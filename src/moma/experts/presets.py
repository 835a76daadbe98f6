"""Expert training presets: the paper's settings (Tables 4 and 5) and RL Zoo's tuned ones.

Each preset names the SB3 algorithm, its keyword arguments, the number of vector envs and the
default training budget. The paper trained its Bullet experts with SAC and gSDE (Tables 4 and 5,
"mostly using the already tuned hyperparameters" of RL Zoo), and its discrete experts with PPO.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ExpertPreset:
    name: str
    algo: str  # "SAC", "PPO" or "DQN"
    kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1
    total_timesteps: int = 1_000_000
    source: str = ""


def _lin(start: float):
    """SB3 accepts a schedule: progress_remaining goes from 1 to 0."""
    return _Linear(start)


class _Linear:
    """A picklable linear schedule (SB3 saves schedules inside model zips)."""

    def __init__(self, start: float):
        self.start = start

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.start

    def __repr__(self) -> str:
        return f"linear({self.start})"


PRESETS: dict[str, ExpertPreset] = {
    p.name: p
    for p in [
        ExpertPreset(
            "sac-bullet",
            "SAC",
            dict(
                buffer_size=300_000,  # Table 4
                batch_size=256,  # Table 4
                gamma=0.98,  # Table 4
                tau=0.02,  # Table 4
                train_freq=64,  # Table 4
                gradient_steps=64,  # Table 4
                learning_rate=7.3e-4,  # Table 4
                learning_starts=10_000,  # RL Zoo
                use_sde=True,  # Table 4: state-dependent exploration
                policy_kwargs=dict(net_arch=[256, 256], log_std_init=-3),  # Table 4; RL Zoo's log_std_init
            ),
            total_timesteps=1_000_000,  # Tables 4 and 5
            source="paper Tables 4 and 5",
        ),
        ExpertPreset(
            "sac-pendulum",
            "SAC",
            dict(learning_rate=1e-3, policy_kwargs=dict(net_arch=[256, 256])),
            total_timesteps=20_000,
            source="RL Zoo",
        ),
        ExpertPreset(
            "ppo-lunarlander",
            "PPO",
            dict(n_steps=1024, batch_size=64, gae_lambda=0.98, gamma=0.999, n_epochs=4, ent_coef=0.01),
            n_envs=16,
            total_timesteps=1_000_000,
            source="RL Zoo (the paper's LunarLander expert: PPO, 64x64)",
        ),
        ExpertPreset(
            "ppo-cartpole",
            "PPO",
            dict(
                n_steps=32,
                batch_size=256,
                gae_lambda=0.8,
                gamma=0.98,
                n_epochs=20,
                ent_coef=0.0,
                learning_rate=_lin(1e-3),
                clip_range=_lin(0.2),
            ),
            n_envs=8,
            total_timesteps=100_000,
            source="RL Zoo",
        ),
    ]
}


def preset_for(env_id: str) -> ExpertPreset:
    from moma.envs import env_info
    from moma.errors import ConfigError

    info = env_info(env_id)
    if info is None or info.preset is None:
        raise ConfigError(f"no expert preset for {env_id!r}; pass --preset (one of {', '.join(PRESETS)})")
    return PRESETS[info.preset]
