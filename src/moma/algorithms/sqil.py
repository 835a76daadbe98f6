"""SQIL: Soft Q Imitation Learning (Reddy et al. 2019; Table 9).

SAC (soft Q-learning DQN for discrete actions) whose replay buffer holds the expert transitions,
labelled 1, beside the learner's, labelled 0, with balanced sampling: half of every batch from the
expert rows. Only the buffer changes (``ImitationReplayBuffer(labels="sqil")``); SB3 trains.

    moma train sqil --env HalfCheetahBulletEnv-v0 \\
        --demos ../shared/data/paper-experts/HalfCheetahBulletEnv-v0/demos.npz --trusted --n-trajs 5
"""

from __future__ import annotations

import dataclasses

from moma.algorithms.online import (
    OffPolicyConfig,
    add_common_cli,
    check_offpolicy_config,
    expert_rows,
    load_expert_dataset,
    make_offpolicy_learner,
    run_cli,
    run_learner,
)

NAME = "sqil"


@dataclasses.dataclass(frozen=True)
class Config(OffPolicyConfig):
    """SQIL's settings: Table 9 (in ``OffPolicyConfig``) with balanced sampling (Reddy et al.)."""

    sampling: str = "balanced"  # Reddy et al.: half expert, half learner rows in every batch


def buffer_kwargs(cfg: Config, expert) -> dict:
    return dict(expert=expert, labels="sqil", sampling=cfg.sampling, expert_fraction=cfg.expert_fraction)


def build(spec, cfg: Config):
    from moma.envs import env_spaces

    obs_space, act_space = env_spaces(spec.env)
    dataset = load_expert_dataset(spec, cfg, obs_space, act_space)
    return make_offpolicy_learner(spec.env, cfg, spec.seed, buffer_kwargs(cfg, expert_rows(dataset, act_space)))


def train_run(spec, ctx) -> dict[str, float]:
    """The trainer contract of ``moma.experiments``: SQIL for ``total_timesteps`` env steps."""
    cfg = ctx.config(Config())
    check_offpolicy_config(cfg)
    model = build(spec, cfg)
    return run_learner(model, spec, cfg, ctx)


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        NAME, help="SQIL (expert 1, learner 0, balanced replay) on SAC / soft Q-learning",
        description="SQIL: SAC with expert transitions rewarded 1 and the learner's 0, sampled half and half.",
    )
    add_common_cli(p, NAME, Config.total_timesteps)
    p.add_argument("--sampling", choices=["standard", "balanced"], default=None, help="replay sampling (default balanced)")
    p.set_defaults(func=lambda args: run_cli(args, NAME, {"sampling": args.sampling}))
