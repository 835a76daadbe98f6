"""ValueDICE (Kostrikov et al. 2019), truly off-policy as the paper's authors ran it (C.2).

pi maximises and nu minimises, on expert data alone,

    J(pi, nu) = log E_{D_E}[exp(nu(s, a) - gamma nu(s', a' ~ pi(s')))] - (1 - gamma) E_{s0}[nu(s0, a0 ~ pi(s0))]

with a gradient penalty on nu (target 1, weight 10, on interpolates between expert inputs and
shuffled (s', pi(s')) inputs: expert states only) and orthogonal regularisation of the policy
(1e-4). No replay or on-policy samples enter any term: the authors' release removed the replay
regulariser that the original code used even when turned off. As in that release, every expert
state serves as an initial state (``init_states="all"``; ``"first"`` uses the trajectories'
first states only).

Trajectories that end early get absorbing states (``moma.game.offline.absorbing_transitions``):
nu sees an indicator dimension; the policy, which never acts in the absorbing state, sees the
real dimensions only and its action there is the zero action the data carries.

The actor is the release's tanh-squashed Gaussian (256x256; mean and log-std, log-std squashed
into [-5, 2]); the game uses reparameterised samples, evaluation and the saved policy its mode
tanh(mean). Both players step simultaneously from one backward pass (the policy's actions enter
nu through a gradient reversal, so one pass gives nu dJ/dnu and pi -dJ/dpi).

Defaults: the released code's flags (batch 256, gamma 0.99, nu lr 1e-3, actor lr 1e-5, 500k
updates). Usage::

    moma train valuedice --env HalfCheetahBulletEnv-v0 --demos demos.npz --trusted --n-trajectories 5
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Sequence

import numpy as np
import torch

from moma.algorithms import offline as O
from moma.config import field
from moma.game.offline import absorbing_transitions, valuedice_losses, valuedice_objective
from moma.game.penalties import gradient_norm_penalty, orthogonal_penalty

NAME = "valuedice"
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # the release's twin_sac.Actor


@dataclass(frozen=True)
class Settings:
    """ValueDICE's hyperparameters: the released code's defaults (the paper used them, C.2); the
    offline loop's fields are ``offline.OfflineConfig``'s."""

    steps: int = field(500_000, "updates (C.2: the defaults, hence 500k)")
    batch_size: int = field(256, "expert minibatch (released code)")
    gamma: float = field(0.99, "discount (released code)")
    lr_nu: float = field(1e-3, "nu learning rate (released code)")
    lr: float = field(1e-5, "actor learning rate (released code)")
    gp_weight: float = field(10.0, "nu gradient-penalty weight (released code: nu_reg)")
    gp_target: float = field(1.0, "target norm of nu's gradient on interpolates (released code)")
    ortho_weight: float = field(1e-4, "actor orthogonal regularisation (released code)")
    init_states: str = field("all", "initial states: 'all' expert states (released code) or 'first' of each trajectory", choices=("all", "first"))
    hidden: tuple[int, ...] = field((256, 256), "hidden sizes, continuous actions (released code)")
    hidden_discrete: tuple[int, ...] = field((64, 64), "hidden sizes, discrete actions (released code)")
    normalize_obs: bool = field(True, "normalise states with the expert data (released code)")
    normalize_eps: float = field(1e-3, "added to the expert std when normalising (released code)")


@dataclass(frozen=True)
class Config(O.OfflineConfig, Settings):
    """ValueDICE's Config: its ``Settings``, then the offline loop's fields."""

    NAME: ClassVar[str] = NAME


class _Reverse(torch.autograd.Function):
    """Identity forward, negated gradient backward: the policy ascends what nu descends."""

    @staticmethod
    def forward(ctx, x):
        return x.view_as(x)

    @staticmethod
    def backward(ctx, g):
        return -g


class ValueDICEStack(O.OfflineStack):
    """S stacked ValueDICE learners (one per seed) on one dataset."""

    nets, optimizers = ("pi", "nu"), ("opt_pi", "opt_nu")

    def __init__(self, cfg: Config, data: O.OfflineData, seeds: Sequence[int]):
        self.cfg, self.data, self.seeds = cfg, data, list(seeds)
        self.hidden = tuple(cfg.hidden_discrete if data.discrete else cfg.hidden)
        tr = data.dataset.transitions()
        acts = data.unit_actions(tr.acts)
        t = absorbing_transitions(data.normalize(tr.obs), acts, data.normalize(tr.next_obs), tr.terminated, data.discrete)
        self.obs = torch.as_tensor(t["obs"])  # (N, d + 1), last dim the absorbing indicator
        self.next_obs = torch.as_tensor(t["next_obs"])
        a = torch.as_tensor(t["acts"])
        self.acts = O.one_hot(a.long(), data.n_actions) if data.discrete else a.float()
        self.next_live = torch.as_tensor(~t["next_absorbing"]).float().unsqueeze(-1)
        self.obs_live = torch.as_tensor(~t["obs_absorbing"]).float().unsqueeze(-1)
        first = data.normalize(data.dataset.initial_obs())
        self.first_obs = torch.as_tensor(np.concatenate([first, np.zeros((len(first), 1), np.float32)], 1))
        d, k = data.obs_dim, data.act_dim
        gens = [O.generator(s) for s in self.seeds]
        out = k if data.discrete else 2 * k
        self.pi = O.StackedMLP((d, *self.hidden, out), gens, init="orthogonal", zero_bias=True)
        self.nu = O.StackedMLP((d + 1 + k, *self.hidden, 1), gens, init="orthogonal", last_bias=False, zero_bias=True)
        self.pi_params, self.nu_params = self.pi.parameters(), self.nu.parameters()
        self.opt_pi = O.make_adam(self.pi_params, cfg.lr)
        self.opt_nu = O.make_adam(self.nu_params, cfg.lr_nu)
        self.random = O.StackedRandomness(self.seeds)

    def draw_chunk(self, chunk: int) -> dict[str, torch.Tensor]:
        b, k = self.cfg.batch_size, self.data.act_dim
        n_first = len(self.first_obs)

        def extra(g, c):
            noise = (lambda shape: -torch.log(-torch.log(torch.rand(*shape, generator=g).clamp(1e-10, 1 - 1e-7)))) \
                if self.data.discrete else (lambda shape: torch.randn(*shape, generator=g))
            return {"noise_next": noise((c, b, k)), "noise_init": noise((c, b, k)), "alpha": torch.rand(c, b, 1, generator=g),
                    "perm": torch.argsort(torch.rand(c, b, generator=g), dim=-1),
                    "first": torch.randint(n_first, (c, b), generator=g)}

        return self.random.draw(chunk, len(self.obs), b, extra)

    def sample_actions(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Reparameterised actions of the actor on real-state dims (obs: (S, B, d))."""
        out = self.pi(obs)
        if self.data.discrete:  # the release's RelaxedOneHotCategorical at temperature 1
            return torch.softmax(out + noise, -1)
        mu, log_std = out.chunk(2, -1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        return torch.tanh(mu + log_std.exp() * noise)

    def terms(self, batch: dict[str, torch.Tensor], reverse: bool = True):
        """J (S,), nu's gradient penalty (S,), pi's orthogonal regulariser (S,) and metrics.
        With ``reverse`` the policy's actions enter nu through the gradient reversal."""
        cfg = self.cfg
        flip = _Reverse.apply if reverse else (lambda x: x)
        idx = batch["idx"]
        obs, acts, nxt = O.gather(self.obs, idx), O.gather(self.acts, idx), O.gather(self.next_obs, idx)
        next_live = O.gather(self.next_live, idx)
        if cfg.init_states == "all":
            init, init_live = obs, O.gather(self.obs_live, idx)
        else:
            init, init_live = O.gather(self.first_obs, batch["first"]), 1.0
        # The policy's actions (zero in the absorbing state), through the gradient reversal.
        a_next = flip(self.sample_actions(nxt[..., :-1], batch["noise_next"]) * next_live)
        a_init = flip(self.sample_actions(init[..., :-1], batch["noise_init"]) * init_live)
        expert_in = torch.cat([obs, acts], -1)
        next_in = torch.cat([nxt, a_next], -1)
        init_in = torch.cat([init, a_init], -1)
        n = obs.shape[1]
        values = self.nu(torch.cat([expert_in, next_in, init_in], 1)).squeeze(-1)  # one pass
        j, m = valuedice_objective(values[:, :n], values[:, n : 2 * n], values[:, 2 * n :], cfg.gamma)
        # nu's gradient penalty on expert inputs mixed with shuffled (s', pi(s')) inputs
        shuffled = torch.gather(next_in.detach(), 1, batch["perm"].unsqueeze(-1).expand_as(next_in))
        alpha = batch["alpha"]
        inter = alpha * expert_in + (1 - alpha) * shuffled
        gp, m_gp = self.critic_penalty(inter, cfg.gp_target, cfg.gp_weight)
        return j, gp, self.policy_regulariser(), {**m, **m_gp}

    def update(self, step: int, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One step of both players from one backward pass (nu first, then pi). Its parts are
        methods a variant overrides: ``critic_penalty`` (nu's), ``policy_regulariser``, and
        ``after_critic_step`` / ``after_policy_step`` (run after each player's optimiser step)."""
        j, gp, ortho, m = self.terms(batch)
        nu_loss, pi_loss = valuedice_losses(j, gp, ortho)
        # One backward: nu gets d(J + gp)/dnu; through the reversal pi gets d(-J)/dpi; ortho only
        # depends on pi. Sum = nu_loss's nu-gradient and pi_loss's pi-gradient.
        grads = torch.autograd.grad((j + gp + ortho).sum(), self.nu_params + self.pi_params)
        O.set_grads(self.nu_params + self.pi_params, grads)
        self.opt_nu.step()
        self.after_critic_step()
        self.opt_pi.step()
        self.after_policy_step()
        return {"objective": m["objective"], "nu_loss": nu_loss.detach(), "pi_loss": pi_loss.detach(),
                "nu_expert": m["nu_expert"], "grad_norm": m["grad_norm"], "gradient_penalty": m["gradient_penalty"]}

    # -- the parts of an update a variant overrides -----------------------------------------------
    def policy_regulariser(self) -> torch.Tensor:
        """(S,) added to the policy's loss: the orthogonal regulariser of its weights (W W^T, the
        release's). The stacked networks are no ``nn.Module``: a weight penalty of another kind goes
        here, as a function of ``self.pi.weights`` (S, out, in) and ``self.pi.biases``."""
        ortho, _ = orthogonal_penalty(self.pi.weights, self.cfg.ortho_weight, gram="rows")
        return ortho

    def critic_penalty(self, points: torch.Tensor, target: float, weight: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(S,) added to nu's loss, and its metrics ``grad_norm`` and ``gradient_penalty``:
        ``weight`` x the two-sided penalty (||grad nu|| - ``target``)^2 at ``points`` (S, B, d),
        expert inputs mixed with shuffled policy inputs. ``self.nu.input_gradient(points)`` is nu's
        input gradient with a graph to its weights."""
        return gradient_norm_penalty(self.nu.input_gradient(points), target, weight)

    def after_critic_step(self) -> None:
        """Called after each optimiser step of nu (a projection of ``self.nu``'s weights, under
        ``torch.no_grad()``, goes here: torch's parametrizations need an ``nn.Module``)."""

    def after_policy_step(self) -> None:
        """Called after each optimiser step of the policy."""

    def policy(self, k: int = 0):
        """Seed k's policy as a ``MomaPolicy``: the actor's mode (tanh of the mean; argmax)."""
        from moma.policies import MomaPolicy

        d = self.data
        policy = MomaPolicy(d.observation_space, d.action_space, hidden=self.hidden, activation="relu",
                            squash="tanh", obs_normalizer=d.normalizer, rescale_actions=d.scaler is not None,
                            meta={"algorithm": NAME, "seed": self.seeds[k]})
        self.pi.copy_to(k, policy.net, rows=None if d.discrete else slice(0, d.act_dim))
        policy.eval()
        return policy



#: The stacked core (S networks in one process): ``STACK(cfg, data, seeds)``.
STACK = ValueDICEStack


class ValueDICE(O.OfflineLearner):
    """ValueDICE as a moma learner: ``ValueDICE(env, demos=..., config=ValueDICE.Config(...), seed=0).learn(n)``.

    ``learn(n)`` makes exactly n gradient updates, however it is split. ``Config.steps`` is the
    planned length: what ``moma.train`` (and ``moma train valuedice``) run when given no length;
    ValueDICE reads it nowhere else."""

    name = NAME
    Config = Config
    Stack = ValueDICEStack
