"""AdVIL: adversarial value-moment imitation, offline (supplementary B.1, equation 4; Table 11).

A deterministic policy pi(s) and a critic f(s, a) play the game of equation (4) on the expert's
(s, a) pairs alone:

    gap(pi, f) = E_{s ~ D_E}[f(s, pi(s))] - E_{(s, a) ~ D_E}[f(s, a)]

The critic maximises the gap with a gradient penalty on interpolates between (s, a) and
(s, pi(s)) (target norm 0.4, weight 10); the policy minimises it plus 0.2 x MSE to the expert
action and an orthogonal regulariser (1e-4). Each update is one policy step then one critic step
on the same minibatch (the critic sees the updated policy), as the released code does. Discrete
actions go through a softmax policy (its probabilities are the action fed to f).

The supplementary warns that AdVIL collapses when trained too long; ``early_stop`` turns on the
collapse detector (``moma.algorithms.collapse``), which watches the policy loss and keeps the
last healthy policy, with no environment needed.

Usage::

    moma train advil --env HalfCheetahBulletEnv-v0 --demos demos.npz --trusted --n-trajectories 5 --seed 0

or ``train(cfg, data, seeds)`` for several seeds stacked in one process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Sequence

import torch

from moma.algorithms import offline as O
from moma.config import field
from moma.game.offline import advil_f_loss, advil_pi_loss
from moma.game.penalties import gradient_norm_penalty, orthogonal_penalty

NAME = "advil"


@dataclass(frozen=True)
class Settings:
    """AdVIL's hyperparameters; defaults are Table 11 and the released code; the
    offline loop's fields are ``offline.OfflineConfig``'s."""

    steps: int = field(50_000, "gradient steps (C.3: 50k for HalfCheetah, 100k for Ant)")
    batch_size: int = field(1024, "minibatch of expert (s, a) pairs (Table 11)")
    lr: float = field(8e-6, "policy learning rate eta_pi (Table 11)")
    lr_f: float = field(8e-4, "critic learning rate eta_f (Table 11)")
    gp_target: float = field(0.4, "target norm of the critic's gradient on interpolates (Table 11)")
    gp_weight: float = field(10.0, "weight of the critic's gradient penalty (Table 11)")
    ortho_weight: float = field(1e-4, "policy orthogonal regularisation (Table 11)")
    mse_weight: float = field(0.2, "policy MSE regularisation towards the expert action (Table 11)")
    max_grad_norm: float = field(40.0, "gradient-norm clipping of both players (Table 11); 0: none")
    clip_after: float = field(0.1, "clip only after this fraction of training (the released code)")
    normalize_obs: bool = field(True, "normalise states with the expert data (Table 11)")
    normalize_eps: float = field(1e-3, "added to the expert std when normalising (released code)")
    hidden: tuple[int, ...] = field((256, 256), "hidden sizes, continuous actions (C.3: as the baselines)")
    hidden_discrete: tuple[int, ...] = field((64, 64), "hidden sizes, discrete actions (released code)")
    squash: str = field("none", "policy output: 'none' (released code: raw, clipped at the env) or 'tanh'", choices=("none", "tanh"))
    init: str = field("orthogonal", "weight init of both networks: 'orthogonal' (released code) or 'torch'", choices=("orthogonal", "torch"))
    ortho_gram: str = field("columns", "orthogonal regulariser on W^T W ('columns', released code) or W W^T ('rows')", choices=("columns", "rows"))
    early_stop: bool = field(False, "stop when the collapse detector fires and keep its chosen policy")
    collapse_threshold: float = field(8.0, "collapse detector: a spike moves more than this many robust sigmas")
    collapse_spikes: int = field(2, "collapse detector: spikes within its window that make a collapse")
    collapse_window: int = field(10, "collapse detector: window, in logged points")
    collapse_warmup: int = field(20, "collapse detector: logged points ignored at the start")


@dataclass(frozen=True)
class Config(O.OfflineConfig, Settings):
    """AdVIL's Config: its ``Settings``, then the offline loop's fields."""

    NAME: ClassVar[str] = NAME
    log_every: int = field(250, "log chunk-mean metrics every this many updates")
    checkpoint_every: int = field(5_000, "checkpoint every this many updates (for resume)")


class AdVILStack(O.OfflineStack):
    """S stacked AdVIL learners (one per seed) on one dataset."""

    nets, optimizers = ("pi", "f"), ("opt_pi", "opt_f")

    def __init__(self, cfg: Config, data: O.OfflineData, seeds: Sequence[int]):
        self.cfg, self.data, self.seeds = cfg, data, list(seeds)
        hidden = cfg.hidden_discrete if data.discrete else cfg.hidden
        self.hidden = tuple(hidden)
        init_gens = [O.generator(s) for s in self.seeds]
        self.pi = O.StackedMLP((data.obs_dim, *hidden, data.act_dim), init_gens, init=cfg.init)
        self.f = O.StackedMLP((data.obs_dim + data.act_dim, *hidden, 1), init_gens, init=cfg.init)
        self.pi_params, self.f_params = self.pi.parameters(), self.f.parameters()
        self.opt_pi = O.make_adam(self.pi_params, cfg.lr)
        self.opt_f = O.make_adam(self.f_params, cfg.lr_f)
        self.random = O.StackedRandomness(self.seeds)
        self.expert_actions = O.one_hot(data.acts, data.n_actions) if data.discrete else data.acts
        self.steps = cfg.steps

    # -- randomness ----------------------------------------------------------------------------
    def draw_chunk(self, chunk: int) -> dict[str, torch.Tensor]:
        b = self.cfg.batch_size
        return self.random.draw(chunk, self.data.n, b, lambda g, c: {"eps": torch.rand(c, b, 1, generator=g)})

    # -- one update ----------------------------------------------------------------------------
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.pi(obs)
        if self.data.discrete:
            return torch.softmax(out, -1)
        return torch.tanh(out) if self.cfg.squash == "tanh" else out

    def update(self, step: int, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One policy step, then one critic step, on one minibatch. Its parts are methods a
        variant overrides: ``policy_regulariser``, ``critic_penalty``, and ``after_policy_step``
        / ``after_critic_step`` (run after each player's optimiser step)."""
        cfg = self.cfg
        idx = batch["idx"]
        obs = O.gather(self.data.obs, idx)  # (S, B, d)
        acts = O.gather(self.expert_actions, idx)  # (S, B, k)
        clip = cfg.max_grad_norm > 0 and step / self.steps > cfg.clip_after

        # policy step: minimise the gap (its learner term) + MSE + orthogonal regulariser
        pi_acts = self.act(obs)
        f_learner = self.f(torch.cat([obs, pi_acts], -1)).squeeze(-1)
        pi_loss, m_pi = advil_pi_loss(f_learner, pi_acts, acts, cfg.mse_weight, self.policy_regulariser())
        # Gradients for pi alone: autograd then skips the critic's weight gradients.
        O.set_grads(self.pi_params, torch.autograd.grad(pi_loss.sum(), self.pi_params))
        if clip:
            O.clip_grad_norm_stacked(self.pi_params, cfg.max_grad_norm)
        self.opt_pi.step()
        self.after_policy_step()

        # critic step: maximise the gap against the updated policy, with the gradient penalty
        with torch.no_grad():
            learner_sa = torch.cat([obs, self.act(obs)], -1)
        expert_sa = torch.cat([obs, acts], -1)
        n = obs.shape[1]
        values = self.f(torch.cat([learner_sa, expert_sa], 1)).squeeze(-1)  # one pass for both
        eps = batch["eps"]
        interpolates = eps * expert_sa + (1 - eps) * learner_sa
        gp, m_gp = self.critic_penalty(interpolates, cfg.gp_target, cfg.gp_weight)
        f_loss, m_f = advil_f_loss(values[:, :n], values[:, n:], gp)
        O.set_grads(self.f_params, torch.autograd.grad(f_loss.sum(), self.f_params))
        if clip:
            O.clip_grad_norm_stacked(self.f_params, cfg.max_grad_norm)
        self.opt_f.step()
        self.after_critic_step()
        return {"pi_loss": m_pi["pi_loss"], "mse": m_pi["mse"], "f_loss": m_f["f_loss"], "gap": m_f["gap"],
                "f_expert": m_f["f_expert"], "f_learner": m_f["f_learner"], "grad_norm": m_gp["grad_norm"],
                "gradient_penalty": m_gp["gradient_penalty"]}

    # -- the parts of an update a variant overrides -----------------------------------------------
    def policy_regulariser(self) -> torch.Tensor:
        """(S,) added to the policy's loss: the orthogonal regulariser of its weights (Table 11).
        The stacked networks are no ``nn.Module``: a weight penalty of another kind goes here, as
        a function of ``self.pi.weights`` (S, out, in) and ``self.pi.biases``."""
        ortho, _ = orthogonal_penalty(self.pi.weights, self.cfg.ortho_weight, gram=self.cfg.ortho_gram)
        return ortho

    def critic_penalty(self, points: torch.Tensor, target: float, weight: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(S,) added to the critic's loss, and its metrics ``grad_norm`` and ``gradient_penalty``:
        ``weight`` x the two-sided penalty (||grad f|| - ``target``)^2 at ``points`` (S, B, d),
        interpolates between expert and policy pairs (Table 11). ``self.f.input_gradient(points)``
        is f's input gradient with a graph to its weights."""
        return gradient_norm_penalty(self.f.input_gradient(points), target, weight)

    def after_policy_step(self) -> None:
        """Called after each optimiser step of the policy (a projection of ``self.pi``'s weights,
        under ``torch.no_grad()``, goes here)."""

    def after_critic_step(self) -> None:
        """Called after each optimiser step of the critic (spectral normalisation of ``self.f``'s
        weights, under ``torch.no_grad()``, goes here: torch's parametrizations need an ``nn.Module``)."""

    # -- the detector, policies, state -----------------------------------------------------------
    def make_detector(self):
        from moma.algorithms.collapse import CollapseConfig, CollapseDetector

        c = self.cfg
        return CollapseDetector(CollapseConfig(warmup=c.collapse_warmup, threshold=c.collapse_threshold,
                                               n_spikes=c.collapse_spikes, window=c.collapse_window))

    def policy(self, k: int = 0):
        from moma.policies import MomaPolicy

        d = self.data
        policy = MomaPolicy(d.observation_space, d.action_space, hidden=self.hidden, activation="relu",
                            squash=self.cfg.squash, obs_normalizer=d.normalizer, rescale_actions=d.scaler is not None,
                            meta={"algorithm": NAME, "seed": self.seeds[k]})
        self.pi.copy_to(k, policy.net)
        policy.eval()
        return policy



#: The stacked core (S networks in one process): ``STACK(cfg, data, seeds)``.
STACK = AdVILStack

#: The paper's per-environment settings (``AdVIL.config_for(env)``; the CLI's defaults): C.3
#: trains 50k steps on HalfCheetah (the Config's default) and 100k on Ant.
PRESETS = {"AntBulletEnv-v0": {"steps": 100_000}}


class AdVIL(O.OfflineLearner):
    """AdVIL as a moma learner: ``AdVIL(env, demos=..., config=AdVIL.Config(...), seed=0).learn(n)``.

    ``learn(n)`` makes exactly n gradient updates, however it is split. ``Config.steps`` is the
    planned length: what ``moma.train`` (and ``moma train advil``) run when given no length, and the
    horizon of ``clip_after`` (clipping starts after ``clip_after * steps`` updates, whatever
    ``learn`` is given)."""

    name = NAME
    Config = Config
    Stack = AdVILStack
    presets = PRESETS
