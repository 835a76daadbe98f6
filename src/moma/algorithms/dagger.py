"""DAgger (Ross, Gordon and Bagnell 2011), as the paper runs it (Tables 13 and 15).

Round 0 rolls out the expert; every later round rolls out the current policy (optionally mixed
step by step with the expert, beta_i = beta ** i), asks the expert to label every visited state,
adds the round to the aggregate and retrains the policy by supervised learning on all of it
(cross-entropy for discrete actions, MSE for continuous ones). J is measured after every round.

On the forest, regressing the demonstrator's two-sided swerves with MSE gives their mean, which is
straight ahead: the failure the paper shows (Figure 4, centre), which DAeQuIL's moments avoid.
How badly DAgger fails depends on round 0's labels: the demonstrator's actions (the default), or
the authors' notebook's (``demo_labels="headings"``: each state's own heading, so "keep going" in
front of every tree). The measured numbers of both are on the documentation's results page.

    moma train dagger --env moma/LunarLanderTruncated-v3 --rounds 10 --trajs-per-round 10 --seed 0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from moma.algorithms.interactive import (
    Aggregate,
    InteractiveConfig,
    InteractiveLearner,
    RoundData,
    make_learner_policy,
)
from moma.config import field
from moma.errors import ConfigError
from moma.game.bc import cross_entropy, squared_error
from moma.seeding import torch_generator


@dataclass(frozen=True)
class Config(InteractiveConfig):
    """DAgger's hyperparameters: the paper's LunarLander values (Table 13); see ``PRESETS``.
    The fields it shares with DAeQuIL are ``InteractiveConfig``'s."""

    NAME: ClassVar[str] = "dagger"

    updates_per_round: int = field(10_000, "gradient steps per round (Table 13: 1e4; Table 15: 5e3 on the forest)")
    bc_loss: str = field("auto", "supervised loss: auto (ce for discrete, mse for continuous), ce or mse", choices=("auto", "ce", "mse"))

    def __post_init__(self):
        super().__post_init__()
        if self.updates_per_round < 0:
            raise ConfigError(f"dagger: updates_per_round must be at least 0, got {self.updates_per_round}")


#: Environment presets: the forest's values (Table 15).
PRESETS = {"moma/Forest-v0": {"updates_per_round": 5_000}}



class DAggerCore:
    """The supervised learner of DAgger: ``update(aggregate, round)`` retrains on every round."""

    def __init__(self, cfg: Config, env_id: str, first: RoundData, seed: int = 0):
        self.cfg, self.env_id = cfg, env_id
        self.policy = make_learner_policy(cfg, env_id, first)
        loss = cfg.bc_loss if cfg.bc_loss != "auto" else ("ce" if self.policy.head == "categorical" else "mse")
        if loss not in ("ce", "mse") or (loss == "ce") != (self.policy.head == "categorical"):
            raise ConfigError(f"dagger: bc_loss {cfg.bc_loss!r} does not fit the {self.policy.head} policy of {env_id} (ce: discrete, mse: continuous)")
        self.loss = loss
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr)
        self.generator = torch_generator(seed)
        self.steps_done = 0

    def supervised_loss(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        raw = self.policy(self.policy.prepare(obs))
        if self.loss == "ce":
            loss = cross_entropy(raw, actions)
            return loss, {"pi_loss": loss.detach(), "accuracy": (raw.argmax(-1) == actions.long()).float().mean()}
        # MSE in the policy's unit action space ([-1, 1]: the env's bounds rescaled)
        target = self.policy.scaler.to_unit(actions) if self.policy.scaler is not None else actions
        loss = squared_error(self.policy.unit_action(raw), target)
        return loss, {"pi_loss": loss.detach()}

    def update(self, aggregate: Aggregate, round_index: int) -> dict[str, float]:
        if not self.cfg.warm_start and round_index > 0:
            for module in self.policy.net.modules():
                if hasattr(module, "reset_parameters"):
                    module.reset_parameters()
            self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=self.cfg.lr)
        data = aggregate.concatenated()
        obs = torch.as_tensor(data["obs"], dtype=torch.float32)
        actions = torch.as_tensor(data["expert_actions"])
        actions = actions.long() if self.loss == "ce" else actions.float().reshape(len(actions), -1)
        totals: dict[str, float] = {}
        self.policy.train()
        for step in range(self.cfg.updates_per_round):
            idx = torch.randint(len(obs), (self.cfg.batch_size,), generator=self.generator)
            loss, metrics = self.supervised_loss(obs[idx], actions[idx])
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            for k, v in metrics.items():
                totals[k] = totals.get(k, 0.0) + float(v)
        self.policy.eval()
        self.steps_done += self.cfg.updates_per_round
        return {k: v / self.cfg.updates_per_round for k, v in totals.items()}

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(),
                "generator": self.generator.get_state(), "steps_done": self.steps_done}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.steps_done = int(state["steps_done"])


class DAgger(InteractiveLearner):
    """DAgger as a moma learner: ``DAgger(env, expert=..., config=DAgger.Config(...), seed=0).learn(rounds)``.

    ``learn(n)`` plays exactly n rounds. ``Config.rounds`` is the planned number: what
    ``moma.train`` (and ``moma train dagger``) run when given no length. ``Config.updates_per_round``
    is the supervised updates made after each round."""

    name = "dagger"
    Config = Config
    presets = PRESETS

    def make_core(self, first: RoundData) -> DAggerCore:
        return DAggerCore(self.config, self.env_id, first, self.seed)
