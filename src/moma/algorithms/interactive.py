"""What DAgger and DAeQuIL share: an expert to ask, rounds of data, the round loop, checkpoints.

Interactive imitation (the on-policy Q family of the paper) alternates rounds:

1. roll out the current policy (round 0: the expert; later rounds: the learner, optionally mixed
   step by step with the expert with probability beta_i = beta ** i, Ross et al. 2011);
2. ask the expert what it would have done in every visited state (``InteractiveExpert.label``);
3. keep the round's states, the learner's actions there and the expert's labels together
   (``RoundData``), aggregated over rounds (``Aggregate``, with an optional cap);
4. let the algorithm update its policy on the aggregate (DAgger: supervised learning; DAeQuIL: a
   fresh discriminator, then a follow-the-regularised-leader step), and evaluate it.

The expert may read more than the learner: on the truncated LunarLander the learner sees 6 dims and
the paper's expert 8 (``info["full_obs"]``); rounds keep both (``RoundData.full_obs``).
"""

from __future__ import annotations

import dataclasses
import time
import typing
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from moma.data.rounds import Aggregate, RoundData
from moma.config import field
from moma.errors import ConfigError
from moma.experts.interactive import ExpertLabeler, InteractiveExpert, as_interactive_expert, resolve_expert  # noqa: F401
from moma.rollout import collect_round
from moma.training.finite import check_finite
from moma.training.learner import Learner




# -- configs, presets and the CLI ------------------------------------------------------------------

#: How round 0's expert states are labelled (``InteractiveConfig.demo_labels``).
DEMO_LABELS = ("actions", "headings")


def label_first_round(data: "RoundData", how: str, env_id: str) -> "RoundData":
    """Round 0's labels by ``how``: the expert's actions (kept), or on the forest each state's own
    heading (``obs[:, 2]``), which is how the authors' notebook labels its demonstrations
    (``U = trajs[:, -1]``: the heading a state was reached with, not the one the demonstrator takes
    from it). Those labels say "keep your heading" at every state, in front of a tree too: the
    swerves are attached to the state after them. It is the protocol behind the paper's Figure 9,
    kept as an option to reproduce it; moma's default labels a state with what the expert did there
    (what each gives is on the documentation's results page; ``benchmarks/forest_protocols.py``
    re-implements the notebook)."""
    if how == "actions":
        return data
    if how != "headings":
        raise ConfigError(f"demo_labels must be one of {DEMO_LABELS}, got {how!r}")
    if env_id != "moma/Forest-v0":
        raise ConfigError(f"demo_labels 'headings' is the forest's (moma/Forest-v0), not {env_id}'s: use 'actions'")
    headings = np.asarray(data.obs, dtype=np.float32)[:, 2:3]
    labels = headings.reshape(np.shape(data.expert_actions)).astype(np.asarray(data.expert_actions).dtype)
    return dataclasses.replace(data, expert_actions=labels)


@dataclass(frozen=True)
class InteractiveConfig:
    """The settings DAgger and DAeQuIL share (Appendix D; Tables 12 to 15). Each learner's
    ``Config`` adds its own fields; ``NAME`` names the learner in errors."""

    NAME: typing.ClassVar[str] = "interactive"

    expert: str = field("auto", "expert: auto (paper expert; forest demonstrator on the forest), paper, forest or a zip")
    rounds: int = field(10, "rounds, round 0 rolling out the expert (Section 6: 10)")
    trajs_per_round: int = field(10, "trajectories rolled out per round (Appendix D: 10)")
    beta: float = field(0.0, "expert mixture: round i executes the expert's action w.p. beta**i (0: pure learner)")
    batch_size: int = field(32, "minibatch size (Tables 12 to 15: 32)")
    lr: float = field(3e-4, "policy Adam learning rate (Appendix D: 3e-4)")
    hidden: tuple[int, ...] = field((64, 64), "policy hidden sizes (Appendix D: two layers of 64)")
    activation: str = field("relu", "hidden activation of every network: relu, tanh or elu", choices=("relu", "tanh", "elu"))
    squash: str = field("tanh", "continuous policy head: tanh (squashed into the action bounds) or none (linear, clipped to the bounds when acting, so its gradient survives past them)", choices=("tanh", "none"))
    max_samples: int | None = field(None, "cap on the aggregated samples (oldest dropped first; none: no cap)")
    warm_start: bool = field(True, "keep training the same policy across rounds (false: re-initialise every round)")
    normalize_obs: bool = field(True, "normalise the policy's observations with round 0's mean and std")
    eval_episodes: int = field(10, "evaluation episodes after every round")
    demo_labels: str = field("actions", "labels of round 0's expert states: actions (what the expert did there) or headings (forest only: each state's own heading, the action that led into it, as the authors' notebook labels its demonstrations)", choices=DEMO_LABELS)

    def __post_init__(self):
        """Errors that name the learner, the field and the expected value."""
        from moma.config import require

        def need(ok: bool, field_name: str, expected: str) -> None:
            require(self, self.NAME, ok, field_name, expected)

        need(self.rounds >= 1, "rounds", "at least 1")
        need(self.trajs_per_round >= 1, "trajs_per_round", "at least 1")
        need(0.0 <= self.beta <= 1.0, "beta", "in [0, 1]")
        need(self.batch_size >= 1, "batch_size", "at least 1")
        need(self.lr > 0, "lr", "positive")
        need(self.eval_episodes >= 1, "eval_episodes", "at least 1")
        need(self.max_samples is None or self.max_samples >= 1, "max_samples", "at least 1 or None")
        need(len(self.hidden) >= 1 and all(int(h) >= 1 for h in self.hidden), "hidden", "a list of positive sizes")
        need(isinstance(self.expert, str) and bool(self.expert), "expert", "auto, paper, forest or a path")


# -- the learner: moma's calling convention for the interactive family ---------------------------------

class RoundUpdater(Protocol):
    """What an interactive algorithm's core provides to ``InteractiveLearner``: its policy, and an
    update on the aggregate after each round."""

    policy: Any

    def update(self, aggregate: Aggregate, round_index: int) -> dict[str, float]: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class InteractiveLearner(Learner):
    """A learner that asks an expert: ``learn(n)`` plays exactly n rounds, each collect, aggregate,
    update; ``Config.rounds`` is the planned number, which ``moma.train`` runs by default.

    Round 0 rolls out the expert (its rollouts are the demonstrations); round i > 0 rolls out the
    current policy (mixed step by step with the expert with probability beta ** i), asks the
    expert to label the visited states and adds them to the aggregate, then the core updates the
    policy on it (``make_core(first_round)`` builds the core once round 0 is in: the policy's
    observation normaliser comes from it). The points are the ends of rounds, with the round's
    metrics; ``moma.training.train`` evaluates and checkpoints after every round.

    expert: anything ``as_interactive_expert`` takes, or a name or path as the config's ``expert``
    field (``resolve_expert``); default: the config's ``expert``.
    """

    unit = "rounds"
    needs = ("expert",)
    device_types = ("cpu",)  # a few thousand samples per round: the CPU

    def __init__(self, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None, seed: int = 0,
                 device: Any = "cpu"):
        super().__init__(env, demos=demos, expert=expert, config=config, seed=seed, device=device)
        if expert is None or isinstance(expert, str):  # a name or a path: "auto", "paper", "forest", a zip
            self.labeler = resolve_expert(self.config.expert if expert is None else expert, self.env_id)
        else:
            self.labeler = as_interactive_expert(expert, self.env_id)
        self.rng = np.random.default_rng([self.seed, 6])  # the expert's labels and the beta mixture
        self.aggregate = Aggregate(self.config.max_samples)
        self.core: RoundUpdater | None = None
        self._round = 0
        self._returns: list[float] = []  # J after each round, as evaluated by moma.training.train

    def make_core(self, first: RoundData) -> RoundUpdater:
        raise NotImplementedError

    @property
    def step(self) -> int:
        return self._round

    def _learn(self, n: int, callbacks, progress: bool) -> None:
        from moma.console import progress_bar
        from moma.seeding import rollout_seed

        cfg = self.config
        end = self._round + n
        with progress_bar(f"{self.name} {self.env_id}: rounds", end, enabled=progress) as advance:
            advance(self._round)
            while self._round < end:
                r = self._round
                t0 = time.time()
                beta = 1.0 if r == 0 else (cfg.beta**r if cfg.beta > 0 else 0.0)
                data = collect_round(None if self.core is None else self.core.policy, self.labeler, self.env_id,
                                     cfg.trajs_per_round, r, seed=rollout_seed(self.seed, r), beta=beta, rng=self.rng)
                if r == 0:
                    data = label_first_round(data, cfg.demo_labels, self.env_id)
                if self.core is None:
                    self.core = self.make_core(data)
                    data = dataclasses.replace(
                        data, learner_actions=np.asarray(self.core.policy.act(data.obs)).reshape(data.expert_actions.shape))
                self.aggregate.add(data)
                t1 = time.time()
                metrics = self.core.update(self.aggregate, r)
                check_finite(self.name, f"in round {r}", metrics, self.core.policy.named_parameters())
                row = {**metrics, "rollout_return": float(np.mean(data.returns)), "round_samples": float(len(data)),
                       "aggregate_samples": float(self.aggregate.n_samples), "beta": float(beta),
                       "time/rollout_s": t1 - t0, "time/update_s": time.time() - t1}
                self._round += 1
                advance(1)
                if callbacks.on_point(self, r, row):
                    break

    def schedule(self):
        from moma.training.driver import Schedule

        c = self.config
        return Schedule(total=c.rounds, eval_every=1, eval_episodes=c.eval_episodes, checkpoint_every=1, at_start=True)

    @property
    def policy(self):
        if self.core is None:
            raise ConfigError(f"{self.name}: no policy before the first round; call learn(1) first")
        return self.core.policy

    def on_evaluated(self, point: dict) -> None:
        self._returns.append(float(point["mean"]))

    def final_metrics(self) -> dict[str, float]:
        later = self._returns[1:] or self._returns[-1:]
        out = {"rounds": float(self._round)}
        if later:
            out["mean_return_after_round0"] = float(np.mean(later))
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"round": self._round, "aggregate": self.aggregate.state_dict(),
                "core": None if self.core is None else self.core.state_dict(),
                "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "returns": list(self._returns)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.aggregate = Aggregate.from_state_dict(state["aggregate"])
        self._round = int(state["round"])
        self.core = None
        if state["core"] is not None:
            self.core = self.make_core(self.aggregate.rounds[0])
            self.core.load_state_dict(state["core"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self._returns = [float(v) for v in state.get("returns", [])]


def make_learner_policy(cfg: Any, env_id: str, first: RoundData):
    """The learner: a ``MomaPolicy`` on the learner's observation, its normaliser fit on round 0."""
    from moma.data import Normalizer
    from moma.envs import make_env
    from moma.policies import MomaPolicy

    env = make_env(env_id)
    obs_space, act_space = env.observation_space, env.action_space
    env.close()
    normalizer = None
    if cfg.normalize_obs:
        obs = first.obs.reshape(len(first.obs), -1).astype(np.float64)
        # a floor on the spread: a coordinate that never moved in round 0 (the forest's bit) is not blown up
        normalizer = Normalizer(obs.mean(0), np.maximum(obs.std(0), 1e-2))
    return MomaPolicy(obs_space, act_space, hidden=tuple(cfg.hidden), activation=cfg.activation, squash=cfg.squash,
                      obs_normalizer=normalizer)


def action_representation(policy, obs: torch.Tensor) -> torch.Tensor:
    """What the moments read of the policy's action: probabilities (discrete) or the action in the
    environment's units (continuous), differentiable in the policy's parameters."""
    raw = policy(policy.prepare(obs))
    if policy.head == "categorical":
        return torch.softmax(raw, dim=-1)
    unit = policy.unit_action(raw)
    return policy.scaler.from_unit(unit) if policy.scaler is not None else unit


def expert_representation(policy, actions: np.ndarray | torch.Tensor) -> torch.Tensor:
    """The expert's labels in the same representation: one-hot (discrete) or the action itself."""
    actions = torch.as_tensor(np.asarray(actions))
    if policy.head == "categorical":
        return torch.nn.functional.one_hot(actions.long().reshape(-1), policy.act_dim).float()
    return actions.float().reshape(len(actions), -1)


__all__ = [
    "Aggregate",
    "ExpertLabeler",
    "InteractiveExpert",
    "InteractiveLearner",
    "RoundData",
    "RoundUpdater",
    "as_interactive_expert",
    "collect_round",
    "resolve_expert",
]
