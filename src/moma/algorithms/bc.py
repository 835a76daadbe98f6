"""Behavioural cloning (Tables 6 and 7): supervised learning of the expert's actions.

Continuous actions: an MLP 256x256 ReLU regressing the expert action in [-1, 1] units with MSE
(``bc_loss="mse"``), or a Gaussian with a state-independent log-std trained by log-likelihood
(``bc_loss="gaussian"``, what imitation's BC on SB3's policy does). Discrete actions: 64x64 and
cross-entropy. No entropy or L2 term (Table 7); 100k gradient steps (Table 6) at batch 32.

Usage::

    moma train bc --env HalfCheetahBulletEnv-v0 --demos demos.npz --trusted --n-trajectories 25
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import torch

from moma.algorithms import offline as O
from moma.config import field
from moma.game.bc import bc_cross_entropy, bc_gaussian_nll, bc_mse_loss

NAME = "bc"


@dataclass(frozen=True)
class Settings:
    """Behavioural cloning's hyperparameters (Tables 6 and 7; imitation's BC defaults otherwise); the
    offline loop's fields are ``offline.OfflineConfig``'s."""

    steps: int = field(100_000, "gradient steps (Table 6: 100k)")
    batch_size: int = field(32, "minibatch size (imitation's BC default)")
    lr: float = field(1e-3, "Adam learning rate (imitation's BC default)")
    bc_loss: str = field("mse", "continuous actions: 'mse' or 'gaussian' (log-likelihood)", choices=("mse", "gaussian"))
    entropy_weight: float = field(0.0, "entropy bonus of the Gaussian loss (Table 7: 0)")
    l2_weight: float = field(0.0, "L2 weight penalty (Table 7: 0)")
    hidden: tuple[int, ...] = field((256, 256), "hidden sizes, continuous actions")
    hidden_discrete: tuple[int, ...] = field((64, 64), "hidden sizes, discrete actions")
    activation: str = field("relu", "hidden activation: 'relu' (C.2) or 'tanh' (SB3's policy, which the authors' BC ran)", choices=("relu", "tanh"))
    init: str = field("torch", "weight init: 'torch' (nn.Linear's) or 'orthogonal'", choices=("torch", "orthogonal"))
    normalize_obs: bool = field(True, "normalise states with the expert data")
    normalize_eps: float = field(1e-3, "added to the expert std when normalising")


@dataclass(frozen=True)
class Config(O.OfflineConfig, Settings):
    """BC's Config: its ``Settings``, then the offline loop's fields."""

    NAME: ClassVar[str] = NAME


class BCStack(O.OfflineStack):
    """S stacked behavioural-cloning learners (one per seed) on one dataset."""

    nets, optimizers = ("pi",), ("opt",)

    def __init__(self, cfg: Config, data: O.OfflineData, seeds: Sequence[int]):
        self.cfg, self.data, self.seeds = cfg, data, list(seeds)
        self.hidden = tuple(cfg.hidden_discrete if data.discrete else cfg.hidden)
        self.gaussian = cfg.bc_loss == "gaussian" and not data.discrete
        self.pi = O.StackedMLP((data.obs_dim, *self.hidden, data.act_dim), [O.generator(s) for s in self.seeds], init=cfg.init,
                               activation=cfg.activation)
        self.params = self.pi.parameters()
        if self.gaussian:
            self.log_std = torch.zeros(len(self.seeds), data.act_dim, requires_grad=True)
            self.params.append(self.log_std)
        self.opt = O.make_adam(self.params, cfg.lr)
        # The common case (MSE, ReLU, no L2) skips autograd: about 1.25x the steps per CPU second at batch 32.
        self.manual_backward = not data.discrete and not self.gaussian and not cfg.l2_weight and cfg.activation == "relu"
        self.random = O.StackedRandomness(self.seeds)

    def draw_chunk(self, chunk: int) -> dict[str, torch.Tensor]:
        return self.random.draw(chunk, self.data.n, self.cfg.batch_size)

    def update(self, step: int, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        idx = batch["idx"]
        obs, acts = O.gather(self.data.obs, idx), O.gather(self.data.acts, idx)
        if self.manual_backward:  # MSE on a ReLU MLP: the backward written out, no graph
            loss, grads = self.pi.mse_grads(obs, acts)
            O.set_grads(self.params, grads)
            self.opt.step()
            return {"loss": loss, "mse": loss}
        out = self.pi(obs)
        if self.data.discrete:
            loss, metrics = bc_cross_entropy(out, acts)
        elif self.gaussian:
            loss, metrics = bc_gaussian_nll(out, self.log_std, acts)
            if cfg.entropy_weight:
                # the Gaussian's entropy is sum(log_std) + const per state
                loss = loss - cfg.entropy_weight * self.log_std.sum(-1)
        else:
            loss, metrics = bc_mse_loss(out, acts)
        if cfg.l2_weight:
            loss = loss + cfg.l2_weight * sum((w**2).sum(dim=(1, 2)) for w in self.pi.weights)
        O.set_grads(self.params, torch.autograd.grad(loss.sum(), self.params))
        self.opt.step()
        return {"loss": loss.detach(), **metrics}

    def policy(self, k: int = 0):
        from moma.policies import MomaPolicy

        d = self.data
        head = "gaussian" if self.gaussian else None
        policy = MomaPolicy(d.observation_space, d.action_space, hidden=self.hidden, activation=self.cfg.activation, head=head,
                            squash="none", obs_normalizer=d.normalizer, rescale_actions=d.scaler is not None,
                            meta={"algorithm": NAME, "seed": self.seeds[k]})
        self.pi.copy_to(k, policy.net)
        if self.gaussian:
            with torch.no_grad():
                policy.log_std.copy_(self.log_std[k])
        policy.eval()
        return policy

    def named_parameters(self):
        yield from super().named_parameters()
        if self.gaussian:
            yield "log_std", self.log_std

    def policy_state(self, k: int) -> dict[str, Any]:
        return {**super().policy_state(k), "log_std": None if not self.gaussian else self.log_std[k].detach().clone()}

    def load_policy_state(self, k: int, state: dict[str, Any]) -> None:
        super().load_policy_state(k, state)
        if self.gaussian:
            with torch.no_grad():
                self.log_std[k].copy_(state["log_std"])

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "log_std": self.log_std.detach().clone() if self.gaussian else None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if self.gaussian:
            with torch.no_grad():
                self.log_std.copy_(state["log_std"])


#: The stacked core (S networks in one process): ``STACK(cfg, data, seeds)``.
STACK = BCStack


class BC(O.OfflineLearner):
    """BC as a moma learner: ``BC(env, demos=..., config=BC.Config(...), seed=0).learn(n)``.

    ``learn(n)`` makes exactly n gradient updates, however it is split. ``Config.steps`` is the
    planned length: what ``moma.train`` (and ``moma train bc``) run when given no length; BC reads
    it nowhere else."""

    name = NAME
    Config = Config
    Stack = BCStack
