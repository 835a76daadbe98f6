"""DAeQuIL: DAgger with on-policy Q moments (supplementary B.3; Tables 12 and 14).

Every round, like DAgger, rolls out the current policy and asks the expert to label the visited
states. Then, instead of regressing the labels:

1. a fresh discriminator f_i is fit as a best response on round i's states,
   f_i = argmax_f E_s[f(m(s, pi_i(s))) - f(m(s, pi_E(s)))] with a gradient penalty (target 0,
   weight 5) at the expert and the learner points, 1e3 Adam steps;
2. the policy takes a follow-the-regularised-leader step: it minimises
   sum_i E_{s in round i}[f_i(m(s, pi(s)))] + bc_weight * l_BC(round 0's expert data),
   every round's discriminator kept (frozen) and all of them evaluated batched.

On the forest the preset follows the authors' code (see ``PRESETS``): round 0 clones the
demonstrations, the FTRL loss weighs every aggregated state the same, and its BC term is pairwise,
which keeps the policy near the demonstrator's mean heading without regressing each state's label.

m(s, a) are the user's moments (``moma.algorithms.moments``): (s, a) by default, action
probabilities for discrete actions; on the forest the crash indicator, the state and
|proposed heading - current heading|. Because f compares moments rather than actions, a learner
can match "large heading change when a tree is ahead" by swerving either way, which is how it gets
through the forest where DAgger's mean action flies into the first tree.

    moma train daequil --env moma/Forest-v0 --rounds 10 --trajs-per-round 10 --seed 0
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
    action_representation,
    expert_representation,
    make_learner_policy,
)
from moma.algorithms.moments import CRASH_MODES, FOREST_UNITS, ForestMoments, MomentMap, StateActionMoments
from moma.config import field, require
from moma.errors import ConfigError
from moma.game.bc import cross_entropy, mse_pairwise, squared_error
from moma.game.onq import discriminator_loss, ftrl_policy_loss
from moma.nets import stack_mlps, stacked_mlp
from moma.nets import mlp
from moma.seeding import torch_generator


#: DAeQuIL's BC losses: cross-entropy (discrete), per-sample MSE, MSE over all pairs of the batch.
BC_LOSSES = ("ce", "mse", "mse-pairwise")


@dataclass(frozen=True)
class Config(InteractiveConfig):
    """DAeQuIL's hyperparameters: the paper's LunarLander values (Table 12); see ``PRESETS``.
    The fields it shares with DAgger are ``InteractiveConfig``'s."""

    NAME: ClassVar[str] = "daequil"

    updates_per_round: int = field(3_000, "policy gradient steps per round (Table 12: 3e3; Table 14: 2e3 on the forest)")
    f_updates_per_round: int = field(1_000, "discriminator gradient steps per round (Tables 12 and 14: 1e3)")
    lr_f: float = field(3e-4, "discriminator Adam learning rate (Appendix D: 3e-4)")
    f_hidden: tuple[int, ...] = field((64, 64), "discriminator hidden sizes (Appendix D: 64; 32 on the forest)")
    gp_weight: float = field(5.0, "f gradient penalty weight (Tables 12 and 14: 5)")
    gp_target: float = field(0.0, "f gradient penalty target (Tables 12 and 14: 0)")
    bc_weight: float = field(1.0, "scale of the BC term on round 0's expert data (Table 12: 1; Table 14: 5e-2)")
    bc_loss: str = field("auto", "BC loss: auto (ce for discrete, mse for continuous), ce, mse, or mse-pairwise (continuous: the mean over every (prediction, label) pair of the batch, which pulls each prediction to the batch's mean label; what the authors' forest code computes)", choices=("auto", *BC_LOSSES))
    moments: str = field("auto", "moments m(s, a): auto (forest on the forest, else state-action), state-action or forest", choices=("auto", "state-action", "forest"))
    forest_crash: str = field("soft", "forest crash moment at the proposed heading: soft (smooth surrogate), hard (exact, no gradient) or bit (the perception bit)", choices=CRASH_MODES)
    forest_units: str = field("unit", "units of the forest moments' state part: unit (x / 100, y / 100, theta / pi) or metres (metres and radians, as the authors' notebook)", choices=FOREST_UNITS)
    f_obs: str = field("full", "states f reads: full (info['full_obs'] where the env has it) or learner", choices=("full", "learner"))
    round_weighting: str = field("rounds", "FTRL weights: rounds (every round's loss weighs 1, bc_weight on BC) or states (every aggregated state weighs the same: round i by |D_i| / N, BC by bc_weight |D_0| / N, as the authors' forest code)", choices=("rounds", "states"))
    first_round: str = field("ftrl", "round 0 (the expert's rollouts): ftrl (a discriminator and the FTRL step, like every round) or bc (behavioural cloning only, no discriminator, as the authors' code)", choices=("ftrl", "bc"))
    first_round_updates: int | None = field(None, "BC steps of round 0 when first_round is bc (none: updates_per_round)")

    def __post_init__(self):
        super().__post_init__()
        checks = [
            (self.updates_per_round >= 0, "updates_per_round", "at least 0"),
            (self.f_updates_per_round >= 0, "f_updates_per_round", "at least 0"),
            (self.lr_f > 0, "lr_f", "positive"),
            (len(self.f_hidden) >= 1 and all(int(h) >= 1 for h in self.f_hidden), "f_hidden", "a list of positive sizes"),
            (self.gp_weight >= 0, "gp_weight", "at least 0"),
            (self.bc_weight >= 0, "bc_weight", "at least 0"),
            (self.first_round_updates is None or self.first_round_updates >= 0, "first_round_updates", "at least 0 or None"),
        ]
        for ok, name, expected in checks:
            require(self, "daequil", ok, name, expected)


#: Environment presets: the forest's values (Table 14, and Appendix D's discriminator of 32), run
#: as the authors' forest code runs them:
#: - the BC term pairwise (``mse-pairwise``: each prediction against every label of the batch,
#:   which pulls it to the batch's mean heading). Per-sample MSE regresses each state's label,
#:   which on the forest is the conditional-mean swerve that flies into the tree;
#: - every aggregated state weighing the same in the FTRL loss (``round_weighting="states"``), so
#:   BC fades as learner data comes in;
#: - round 0 cloning the demonstrations (``first_round="bc"``, 5e3 steps as DAgger's Table 15).
#: What each of the three buys is measured on the documentation's results page.
PRESETS = {"moma/Forest-v0": {"updates_per_round": 2_000, "bc_weight": 5e-2, "f_hidden": (32, 32), "bc_loss": "mse-pairwise",
                              "round_weighting": "states", "first_round": "bc", "first_round_updates": 5_000}}



def make_moments(cfg: Config, env_id: str, obs_dim: int, act_dim: int) -> MomentMap:
    kind = cfg.moments if cfg.moments != "auto" else ("forest" if env_id == "moma/Forest-v0" else "state-action")
    if kind == "forest":
        return ForestMoments(crash=cfg.forest_crash, units=cfg.forest_units)
    if kind == "state-action":
        return StateActionMoments(obs_dim, act_dim)
    raise ConfigError(f"daequil: moments must be auto, state-action or forest, got {cfg.moments!r}")


class DAeQuILCore:
    """DAeQuIL's two players; ``update(aggregate, round)`` fits f_round, then steps the policy.

    ``moments``: a moment map (``moma.algorithms.moments``); default from the config.
    ``discriminators``: round -> its frozen f_i (kept for every round).
    """

    def __init__(self, cfg: Config, env_id: str, first: RoundData, seed: int = 0, moments: MomentMap | None = None):
        self.cfg, self.env_id = cfg, env_id
        self.policy = make_learner_policy(cfg, env_id, first)
        discrete = self.policy.head == "categorical"
        bc = cfg.bc_loss if cfg.bc_loss != "auto" else ("ce" if discrete else "mse")
        if bc not in BC_LOSSES or (bc == "ce") != discrete:
            raise ConfigError(f"daequil: bc_loss {cfg.bc_loss!r} does not fit the {self.policy.head} policy of {env_id}")
        self.bc = bc
        m_obs_dim = first.moment_obs(cfg.f_obs).reshape(len(first), -1).shape[1]
        self.moments = moments or make_moments(cfg, env_id, m_obs_dim, self.policy.act_dim)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr)
        self.generator = torch_generator(seed)
        self.seed = seed
        self.discriminators: dict[int, torch.nn.Sequential] = {}

    # -- the discriminator's best response on one round ----------------------------------------------
    def new_discriminator(self, round_index: int) -> torch.nn.Sequential:
        with torch.random.fork_rng():  # f_i's initial weights: from the seed and the round, global RNG untouched
            torch.manual_seed(self.seed * 1_000 + round_index)
            return mlp(self.moments.dim, 1, tuple(self.cfg.f_hidden), self.cfg.activation)

    def round_moments(self, data: RoundData) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(learner obs, moment obs, expert moments) of a round, as tensors."""
        obs = torch.as_tensor(data.obs, dtype=torch.float32)
        m_obs = torch.as_tensor(data.moment_obs(self.cfg.f_obs), dtype=torch.float32).reshape(len(data), -1)
        expert_m = self.moments(m_obs, expert_representation(self.policy, data.expert_actions)).detach()
        return obs, m_obs, expert_m

    def fit_discriminator(self, data: RoundData) -> tuple[torch.nn.Sequential, dict[str, float]]:
        """f_i = argmax E[f(m(s, pi_i(s))) - f(m(s, pi_E(s)))] - penalty on round i's states."""
        obs, m_obs, expert_m = self.round_moments(data)
        with torch.no_grad():
            learner_m = self.moments(m_obs, action_representation(self.policy, obs))
        f = self.new_discriminator(data.round)
        opt = torch.optim.Adam(f.parameters(), lr=self.cfg.lr_f)
        totals: dict[str, float] = {}
        for _ in range(self.cfg.f_updates_per_round):
            idx = torch.randint(len(obs), (self.cfg.batch_size,), generator=self.generator)
            loss, metrics = discriminator_loss(f, learner_m[idx], expert_m[idx], self.cfg.gp_weight, self.cfg.gp_target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            for k, v in metrics.items():
                totals[k] = totals.get(k, 0.0) + float(v)
        with torch.no_grad():  # the best response's payoff on the whole round, after fitting
            gap = (f(learner_m).mean() - f(expert_m).mean()).item()
        f.requires_grad_(False)
        return f, {**{k: v / max(self.cfg.f_updates_per_round, 1) for k, v in totals.items()}, "f_gap_round": gap}

    # -- the policy's FTRL step -----------------------------------------------------------------------
    def bc_loss(self, obs: torch.Tensor, actions: torch.Tensor, per_sample: bool = False) -> torch.Tensor:
        """The BC term by ``bc_loss``; ``per_sample`` regresses each state's label whatever it is."""
        raw = self.policy(self.policy.prepare(obs))
        if self.bc == "ce":
            return cross_entropy(raw, actions)
        target = self.policy.scaler.to_unit(actions) if self.policy.scaler is not None else actions
        loss = mse_pairwise if self.bc == "mse-pairwise" and not per_sample else squared_error
        return loss(self.policy.unit_action(raw), target)

    def policy_loss(self, batches: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]], layers, bc_obs, bc_actions,
                    round_weights: torch.Tensor | None = None, bc_weight: float | None = None):
        """The FTRL loss on one batch per round: ``batches[k] = (obs, moment obs, expert moments)``
        of round k's samples (equal batch sizes), ``layers`` the rounds' stacked discriminators.
        ``round_weights``, ``bc_weight``: the weights of the rounds' gaps and of BC (default: 1
        each and the config's bc_weight; see ``ftrl_weights``)."""
        k, b = len(batches), len(batches[0][0])
        obs = torch.cat([o for o, _, _ in batches])
        m_obs = torch.cat([m for _, m, _ in batches])
        expert_m = torch.stack([e for _, _, e in batches])
        learner_m = self.moments(m_obs, action_representation(self.policy, obs)).reshape(k, b, -1)
        f_learner = stacked_mlp(layers, learner_m, self.cfg.activation).squeeze(-1)
        f_expert = stacked_mlp(layers, expert_m, self.cfg.activation).squeeze(-1)
        scale = self.cfg.bc_weight if bc_weight is None else bc_weight
        return ftrl_policy_loss(f_learner, f_expert, self.bc_loss(bc_obs, bc_actions), scale, round_weights)

    def ftrl_weights(self, round_sizes: list[int], n_first: int, n_total: int) -> tuple[torch.Tensor | None, float]:
        """(weights of the rounds' gaps, weight of BC) by ``round_weighting``.

        rounds: every round's gap weighs 1 and BC ``bc_weight`` (FTRL on the sum of the rounds' losses).
        states: every aggregated state weighs the same, so round i's gap weighs |D_i| / N and BC
        ``bc_weight`` |D_0| / N, N the aggregate's size: the authors' forest code, whose loss is the
        mean over all aggregated states of their round's f, times (1 - |D_0| / N), plus
        ``bc_weight`` |D_0| / N times BC. Long rollouts then count for more than short ones, and BC
        fades as learner data comes in.
        """
        if self.cfg.round_weighting == "rounds":
            return None, self.cfg.bc_weight
        n = float(n_total)
        return torch.tensor([size / n for size in round_sizes], dtype=torch.float32), self.cfg.bc_weight * n_first / n

    def bc_data(self, first: RoundData) -> tuple[torch.Tensor, torch.Tensor]:
        """Round 0's (observations, expert labels) as the BC term reads them."""
        actions = torch.as_tensor(first.expert_actions)
        actions = actions.long() if self.bc == "ce" else actions.float().reshape(len(actions), -1)
        return torch.as_tensor(first.obs, dtype=torch.float32), actions

    def clone_first_round(self, first: RoundData) -> dict[str, float]:
        """Round 0 with ``first_round="bc"``: behavioural cloning on the expert's rollouts alone,
        each state's label regressed (the authors' round 0), whatever the FTRL step's BC term."""
        obs, actions = self.bc_data(first)
        steps = self.cfg.updates_per_round if self.cfg.first_round_updates is None else self.cfg.first_round_updates
        total = 0.0
        for _ in range(steps):
            j = torch.randint(len(obs), (self.cfg.batch_size,), generator=self.generator)
            loss = self.bc_loss(obs[j], actions[j], per_sample=True)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            total += float(loss.detach())
        self.policy.eval()
        return {"bc_loss": total / max(steps, 1), "discriminators": 0.0}

    def update(self, aggregate: Aggregate, round_index: int) -> dict[str, float]:
        if not self.cfg.warm_start and round_index > 0:
            for module in self.policy.net.modules():
                if hasattr(module, "reset_parameters"):
                    module.reset_parameters()
            self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=self.cfg.lr)
        self.policy.eval()
        for r in list(self.discriminators):  # rounds dropped by the cap take their f with them
            if r not in aggregate.round_ids:
                del self.discriminators[r]
        first = aggregate.rounds[0]
        if round_index == 0 and self.cfg.first_round == "bc":
            return self.clone_first_round(first)
        f, f_metrics = self.fit_discriminator(aggregate.get(round_index))
        self.discriminators[round_index] = f
        rounds = [r for r in aggregate.round_ids if r in self.discriminators]
        layers = stack_mlps([self.discriminators[r] for r in rounds])
        per_round = [self.round_moments(aggregate.get(r)) for r in rounds]
        round_weights, bc_weight = self.ftrl_weights([len(aggregate.get(r)) for r in rounds], len(first), aggregate.n_samples)
        bc_obs, bc_actions = self.bc_data(first)
        totals: dict[str, float] = {}
        bs = self.cfg.batch_size
        for _ in range(self.cfg.updates_per_round):
            batches = []
            for obs, m_obs, expert_m in per_round:
                idx = torch.randint(len(obs), (bs,), generator=self.generator)
                batches.append((obs[idx], m_obs[idx], expert_m[idx]))
            j = torch.randint(len(bc_obs), (bs,), generator=self.generator)
            loss, metrics = self.policy_loss(batches, layers, bc_obs[j], bc_actions[j], round_weights, bc_weight)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            for k, v in metrics.items():
                totals[k] = totals.get(k, 0.0) + float(v)
        self.policy.eval()
        return {**f_metrics, **{k: v / max(self.cfg.updates_per_round, 1) for k, v in totals.items()},
                "discriminators": float(len(rounds))}

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(),
                "generator": self.generator.get_state(),
                "discriminators": {r: f.state_dict() for r, f in self.discriminators.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.discriminators = {}
        for r, sd in state["discriminators"].items():
            f = mlp(self.moments.dim, 1, tuple(self.cfg.f_hidden), self.cfg.activation)
            f.load_state_dict(sd)
            f.requires_grad_(False)
            self.discriminators[int(r)] = f


class DAeQuIL(InteractiveLearner):
    """DAeQuIL as a moma learner: ``DAeQuIL(env, expert=..., config=DAeQuIL.Config(...), seed=0).learn(rounds)``.

    ``learn(n)`` plays exactly n rounds. ``Config.rounds`` is the planned number: what
    ``moma.train`` (and ``moma train daequil``) run when given no length. ``updates_per_round`` and
    ``f_updates_per_round`` are the policy's and the discriminator's updates after each round.

    ``moments``: a moment map m(s, a) (``moma.algorithms.moments``); default from the config."""

    name = "daequil"
    Config = Config
    presets = PRESETS

    def __init__(self, env, *, demos=None, expert=None, config=None, seed: int = 0, moments: MomentMap | None = None,
                 device="cpu"):
        self.moments = moments
        super().__init__(env, demos=demos, expert=expert, config=config, seed=seed, device=device)

    def make_core(self, first: RoundData) -> DAeQuILCore:
        return DAeQuILCore(self.config, self.env_id, first, self.seed, self.moments)
