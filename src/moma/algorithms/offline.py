"""What the offline learners (BC, AdVIL, ValueDICE) share: data on tensors, stacked networks,
per-network optimisation, and one trainer loop.

Speed comes from overhead, not arithmetic, for MLPs this small on a CPU, so:

- the demonstrations become tensors once (normalised states, actions in [-1, 1]); minibatch
  indices for a whole chunk of updates are drawn at once from seeded ``torch.Generator`` s and
  rows are gathered by ``index_select`` (never per-sample Python, never a DataLoader);
- S networks of one algorithm (S seeds, or S data subsets of one size) are trained in one
  process as *stacked* tensors: each weight is (S, out, in) and every layer is one batched
  matrix product (``torch.baddbmm``), so 5 seeds cost far less than 5 runs. Seed k draws its
  initial weights and its minibatches from its own generators, exactly as a run of that seed
  alone does, so the stacked results equal separate runs (tests/algorithms/test_offline.py);
- losses are summed over the S networks (their gradients do not mix), Adam is elementwise
  (``foreach``), and gradient-norm clipping is per network;
- metrics stay tensors and are synchronised once per chunk of ``log_every`` updates, when they and
  the weights are checked to be finite (``moma.training.finite``: a NaN stops training there).

``fit(learner, ...)`` runs any learner that provides ``draw(generator, chunk)`` (its randomness
for ``chunk`` updates), ``update(step, batch)`` (one update of all S networks, returning a dict
of (S,) metric tensors), ``policy(k)`` (a ``MomaPolicy`` for network k), ``state_dict()`` and
``load_state_dict()``, and optionally ``named_parameters()`` (checked to be finite after each chunk).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, Sequence

import numpy as np
import torch

from moma.config import field
from moma.data import ActionScaler, Dataset, Normalizer, load_demos
from moma.errors import ConfigError
from moma.nets import StackedMLP, generator, place, resolve_device  # noqa: F401  (the offline learners' networks)
from moma.training.finite import check_finite
from moma.training.learner import CallbackList, Learner

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OfflineConfig:
    """The loop fields every offline Config shares (how often it logs, evaluates and checkpoints),
    and their checks. An algorithm's Config is ``Config(OfflineConfig, Settings)``: its own
    ``Settings`` (``steps`` first) come first in the field order (``moma train NAME --help``), these
    after them; a Config redeclares a field here to give it its own default. ``NAME`` names the
    learner in errors."""

    NAME: ClassVar[str] = "offline"
    log_every: int = field(500, "log chunk-mean metrics every this many updates")
    eval_every: int = field(0, "evaluate every this many updates (0: only at the end)")
    eval_episodes: int = field(10, "episodes per evaluation (the paper: 10)")
    eval_seed: int = field(1_000_000, "seed of the first evaluation episode")
    checkpoint_every: int = field(10_000, "checkpoint every this many updates (for resume)")
    progress: bool = field(True, "draw a progress bar")

    def __post_init__(self):
        check_offline_config(self, self.NAME)


def check_offline_config(cfg: Any, name: str) -> None:
    """The ranges every offline Config shares, in one place (each Config's ``__post_init__`` calls it)."""
    from moma.config import require

    def need(ok: bool, field_name: str, expected: str) -> None:
        require(cfg, name, ok, field_name, expected)

    need(cfg.steps >= 1, "steps", "at least 1")
    need(cfg.batch_size >= 1, "batch_size", "at least 1")
    for f in dataclasses.fields(cfg):
        if f.name.startswith("lr"):
            need(getattr(cfg, f.name) >= 0, f.name, "at least 0 (0 freezes that player)")
        if f.name.startswith("hidden"):
            need(len(getattr(cfg, f.name)) >= 1 and all(h >= 1 for h in getattr(cfg, f.name)), f.name, "a list of positive sizes")
    need(cfg.log_every >= 1, "log_every", "at least 1")
    need(cfg.eval_every >= 0, "eval_every", "at least 0 (0: only at the end)")
    need(cfg.eval_episodes >= 1, "eval_episodes", "at least 1")
    need(cfg.checkpoint_every >= 0, "checkpoint_every", "at least 0 (0: never)")
    need(cfg.eval_seed >= 0, "eval_seed", "at least 0")
    need(cfg.normalize_eps >= 0, "normalize_eps", "at least 0")


# -- data ----------------------------------------------------------------------------------------


@dataclass
class OfflineData:
    """Demonstrations as tensors, ready for offline learners.

    obs: (N, d) float32 normalised states; acts: (N, k) float32 in [-1, 1], or (N,) int64 for
    discrete actions; normalizer and scaler: how the policy maps env observations and actions.
    ``dataset`` is the trajectories it came from (for transitions and initial states).
    """

    dataset: Dataset
    env_id: str
    obs: torch.Tensor
    acts: torch.Tensor
    normalizer: Normalizer | None
    scaler: ActionScaler | None
    discrete: bool
    n_actions: int
    observation_space: Any
    action_space: Any

    @property
    def n(self) -> int:
        return len(self.obs)

    @property
    def obs_dim(self) -> int:
        return int(self.obs.shape[1])

    @property
    def act_dim(self) -> int:
        """Width of an action as the networks see it (one-hot width for discrete actions)."""
        return self.n_actions if self.discrete else int(self.acts.shape[1])

    def unit_actions(self, acts: np.ndarray) -> np.ndarray:
        if self.discrete:
            return np.asarray(acts).astype(np.int64).reshape(len(acts))
        acts = np.asarray(acts, dtype=np.float64).reshape(len(acts), -1)
        return (self.scaler.to_unit(acts) if self.scaler is not None else acts).astype(np.float32)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        return (self.normalizer(obs) if self.normalizer is not None else obs).astype(np.float32)


def prepare_data(
    dataset: Dataset,
    env_id: str,
    normalize_obs: bool = True,
    normalize_eps: float = 1e-3,
    rescale_actions: bool = True,
) -> OfflineData:
    """Tensors for learning from ``dataset`` on ``env_id``: states normalised with the expert
    data (mean, std + ``normalize_eps``: the released codes use 1e-3), actions rescaled to
    [-1, 1] (Table 11). Checks the data against the environment's spaces."""
    import gymnasium as gym

    from moma.envs import make_env

    env = make_env(env_id)
    try:
        observation_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    dataset.check_spaces(observation_space, action_space)
    discrete = isinstance(action_space, gym.spaces.Discrete)
    obs, acts = dataset.pairs()
    normalizer = None
    if normalize_obs:
        full = dataset.obs_normalizer(eps=normalize_eps)
        normalizer = Normalizer(full.mean.reshape(-1), full.std.reshape(-1), eps=normalize_eps)
    scaler = None
    if not discrete and rescale_actions and np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all():
        scaler = ActionScaler.from_space(action_space)
    data = OfflineData(
        dataset=dataset, env_id=env_id, obs=torch.empty(0), acts=torch.empty(0), normalizer=normalizer,
        scaler=scaler, discrete=discrete, n_actions=int(action_space.n) if discrete else 0,
        observation_space=observation_space, action_space=action_space,
    )
    data.obs = torch.as_tensor(data.normalize(obs))
    data.acts = torch.as_tensor(data.unit_actions(acts))
    return data


def load_data(
    path: str | Path,
    env_id: str,
    n_trajectories: int | None = None,
    trusted: bool = False,
    normalize_obs: bool = True,
    normalize_eps: float = 1e-3,
) -> OfflineData:
    """Load demonstrations (moma's format, or the paper's with ``trusted``), keep the first
    ``n_trajectories`` (the paper's data-size sweeps) and prepare them."""
    if path is None:
        raise ConfigError("offline learners need demonstrations: give --demos FILE (spec.data)")
    dataset = load_demos(path, trusted=trusted, env_id=env_id)
    if n_trajectories is not None:
        dataset = dataset.first(int(n_trajectories))
    return prepare_data(dataset, env_id, normalize_obs=normalize_obs, normalize_eps=normalize_eps)


def one_hot(acts: torch.Tensor, n: int) -> torch.Tensor:
    return torch.nn.functional.one_hot(acts, n).to(torch.float32)


# -- stacked networks (moma.nets.StackedMLP) and their optimisation -------------------------------


def make_adam(params: Sequence[torch.Tensor], lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> torch.optim.Adam:
    """Adam with the fused step (one kernel over all parameters; torch >= 2.4 on CPU), else the
    multi-tensor one. Elementwise, so the S stacked networks are optimised exactly as S separate
    ones. On BC's 74k parameters a fused step took 446 us against foreach's 1,073 (wall time, a
    loaded 2-core machine). It needs gradients laid out like their parameters: give them with
    ``set_grads``."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, betas=betas, eps=eps, fused=True)
    except (RuntimeError, TypeError, ValueError):  # an older torch without CPU fused Adam
        return torch.optim.Adam(params, lr=lr, betas=betas, eps=eps, foreach=True)


def load_adam_state(opt: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    """Restore an optimiser made by ``make_adam`` from a checkpoint, keeping this torch's step
    kind: a checkpoint carries its ``fused``/``foreach`` flags, and a fused one loaded where CPU
    fused Adam does not exist would fail at its first step."""
    kinds = [(g.get("fused"), g.get("foreach")) for g in opt.param_groups]
    opt.load_state_dict(state)
    for group, (fused, foreach) in zip(opt.param_groups, kinds):
        group["fused"], group["foreach"] = fused, foreach


def clip_grad_norm_stacked(params: Sequence[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Clip each stacked network's gradient to ``max_norm`` (the norm over all its parameters,
    ``torch.nn.utils.clip_grad_norm_``'s rule per network). Returns the (S,) norms before clipping."""
    grads = [p.grad for p in params if p.grad is not None]
    sq = torch.stack([g.flatten(1).pow(2).sum(1) for g in grads]).sum(0)  # (S,)
    norm = sq.sqrt()
    scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norm


def set_grads(params: Sequence[torch.Tensor], grads: Sequence[torch.Tensor | None]) -> None:
    """Give each parameter its gradient, laid out in memory as the parameter is.

    The layout matters: torch's fused CPU Adam (``make_adam``) reads a gradient whose strides
    differ from its parameter's (bmm's backward returns transposed ones for stacked weights) in
    the wrong order, silently (torch 2.13; tests/algorithms/test_offline.py checks the guard)."""
    for p, g in zip(params, grads):
        p.grad = g if g is None or g.stride() == p.stride() else torch.empty_like(p).copy_(g)


# -- the trainer loop -----------------------------------------------------------------------------


def fit(
    learner: Any,
    steps: int,
    *,
    log_every: int = 250,
    on_chunk: Callable[[int, dict[str, np.ndarray]], bool | None] | None = None,
    start_step: int = 0,
    progress: bool = True,
    description: str = "training",
) -> tuple[int, float]:
    """Run ``learner`` from ``start_step`` to ``steps`` updates in chunks of ``log_every``.

    After each chunk ``on_chunk(step, metrics)`` gets the chunk means ((S,) arrays); it logs,
    evaluates, checkpoints, and returns True to stop early. Returns (last step, seconds).
    """
    from moma.console import progress_bar

    t0 = time.time()
    step = start_step
    with progress_bar(description, total=steps, enabled=progress) as advance:
        if start_step:
            advance(start_step)
        while step < steps:
            chunk = min(log_every, steps - step)
            batches = learner.draw_chunk(chunk)
            sums: dict[str, torch.Tensor] = {}
            for t in range(chunk):
                metrics = learner.update(step + t, {k: v[t] for k, v in batches.items()})
                for key, value in metrics.items():
                    sums[key] = value if key not in sums else sums[key] + value
            step += chunk
            advance(chunk)
            means = {k: (v / chunk).cpu().numpy().astype(np.float64) for k, v in sums.items()}
            check_finite(description, f"in the {chunk} updates up to update {step}", means,
                         learner.named_parameters() if hasattr(learner, "named_parameters") else ())
            if on_chunk is not None and on_chunk(step, means):
                break
    return step, time.time() - t0


class StackedRandomness:
    """One generator per stacked network for its minibatches and noise.

    ``draw(chunk, n, batch_size, extra)`` gives, for ``chunk`` updates, the minibatch indices
    (chunk, S, B) and any noise the learner asks for via ``extra(generator, chunk)`` (a dict of
    (chunk, ...) tensors), stacked to (chunk, S, ...). Network k's stream depends only on its seed.
    """

    def __init__(self, seeds: Sequence[int], offset: int = 7919):
        # A different stream from the weights' initialisation (seed + offset).
        from moma.seeding import minibatch_seed

        self.generators = [generator(minibatch_seed(s, offset)) for s in seeds]
        self.device: torch.device | None = None  # where the draws go (moma.nets.place sets it)

    def draw(self, chunk: int, n: int, batch_size: int, extra: Callable | None = None) -> dict[str, torch.Tensor]:
        per: list[dict[str, torch.Tensor]] = []
        for g in self.generators:
            d = {"idx": torch.randint(n, (chunk, batch_size), generator=g)}
            if extra is not None:
                d.update(extra(g, chunk))
            per.append(d)
        return {k: torch.stack([d[k] for d in per], dim=1).to(self.device) for k in per[0]}

    def state_dict(self) -> list[torch.Tensor]:
        return [g.get_state() for g in self.generators]

    def load_state_dict(self, states: list[torch.Tensor]) -> None:
        for g, s in zip(self.generators, states):
            g.set_state(s)


class OfflineStack:
    """What the stacked cores (``BCStack``, ``AdVILStack``, ``ValueDICEStack``) share: their state
    (the networks named in ``nets``, the ``make_adam`` optimisers named in ``optimizers``, the
    minibatch generators ``random``) and network k's policy weights (``pi``'s) for the collapse
    detector."""

    nets: ClassVar[tuple[str, ...]] = ("pi",)
    optimizers: ClassVar[tuple[str, ...]] = ()
    pi: StackedMLP
    random: StackedRandomness

    def state_dict(self) -> dict[str, Any]:
        return {**{name: getattr(self, name).state_dict() for name in self.nets},
                **{name: getattr(self, name).state_dict() for name in self.optimizers}, "random": self.random.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in self.nets:
            getattr(self, name).load_state_dict(state[name])
        for name in self.optimizers:
            load_adam_state(getattr(self, name), state[name])
        self.random.load_state_dict(state["random"])

    def named_parameters(self) -> Iterator[tuple[str, torch.Tensor]]:
        """(name, tensor) of every network's weights and biases, for the finiteness check."""
        for name in self.nets:
            net = getattr(self, name)
            yield from ((f"{name}.weights[{i}]", w) for i, w in enumerate(net.weights))
            yield from ((f"{name}.biases[{i}]", b) for i, b in enumerate(net.biases) if b is not None)

    def policy_state(self, k: int) -> dict[str, Any]:
        return {"weights": [w[k].detach().clone() for w in self.pi.weights],
                "biases": [b[k].detach().clone() for b in self.pi.biases]}

    def load_policy_state(self, k: int, state: dict[str, Any]) -> None:
        with torch.no_grad():
            for w, s in zip(self.pi.weights, state["weights"]):
                w[k].copy_(s)
            for b, s in zip(self.pi.biases, state["biases"]):
                b[k].copy_(s)


def gather(table: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows of ``table`` (N, ...) at ``idx`` (S, B) -> (S, B, ...), one index_select."""
    return table.index_select(0, idx.reshape(-1)).view(*idx.shape, *table.shape[1:])


# -- the learner: moma's calling convention for the offline family ---------------------------------


class OfflineLearner(Learner):
    """A learner from demonstrations alone, one network of ``Stack`` (the algorithm's stacked core).

    ``learn(n)`` makes exactly n gradient updates; ``Config.steps`` is the planned length, which
    ``moma.train`` runs by default (SB3's convention: ``learn`` decides how long, and a schedule
    that needs a horizon, AdVIL's ``clip_after``, reads it from the config). Minibatches are drawn a chunk of ``log_every`` updates
    at a time; a call that ends inside a chunk keeps the rest of it for the next call, so any
    split of the updates into ``learn`` calls gives the numbers of one call. The points (see
    ``moma.training.learner``) are the chunk ends, with the chunk's mean metrics. With a collapse
    detector (AdVIL's ``early_stop``) the learner stops when it fires and its policy becomes the
    detector's choice.
    """

    unit = "updates"
    needs = ("demos",)
    Stack: ClassVar[type]

    def __init__(self, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None, seed: int = 0,
                 device: Any = "cpu"):
        super().__init__(env, demos=demos, expert=expert, config=config, seed=seed, device=device)
        cfg = self.config
        self.data = prepare_data(self.demos, self.env_id, normalize_obs=cfg.normalize_obs, normalize_eps=cfg.normalize_eps)
        self.core = place(self.Stack(cfg, self.data, [self.seed]), self.device)
        self.detector = self.core.make_detector() if hasattr(self.core, "make_detector") else None
        self._step = 0
        self._pending: list | None = None  # [chunk of draws, next index]
        self._sums: dict[str, torch.Tensor] = {}
        self.last_metrics: dict[str, float] = {}
        self.choice: str = "last"

    @classmethod
    def train_stacked(cls, cfg: Any, data: OfflineData, seeds: Sequence[int] = (0,), on_chunk=None, device: Any = "cpu") -> Any:
        """Train len(seeds) networks of ``Stack`` in this process on prepared ``data``, for
        ``cfg.steps`` updates (seed k draws exactly as a run of that seed alone) on ``device``
        (``moma.nets.resolve_device``); returns the stack (``stack.policy(k)`` is seed k's policy)."""
        device = resolve_device(device, cls.name)  # before any work: a missing CUDA fails in one line
        stack = place(cls.Stack(cfg, data, seeds), device)
        fit(stack, cfg.steps, log_every=cfg.log_every, on_chunk=on_chunk, progress=cfg.progress, description=cls.name)
        return stack

    @property
    def step(self) -> int:
        return self._step

    def _learn(self, n: int, callbacks: CallbackList, progress: bool) -> None:
        from moma.console import progress_bar

        chunk = int(self.config.log_every)
        end = self._step + n
        with progress_bar(f"{self.name} {self.env_id}", total=end, enabled=progress) as advance:
            advance(self._step)
            while self._step < end:
                if self._pending is None:
                    self._pending = [self.core.draw_chunk(chunk), 0]
                batches, pos = self._pending
                take = min(chunk - pos, end - self._step)
                for t in range(pos, pos + take):
                    metrics = self.core.update(self._step, {k: v[t] for k, v in batches.items()})
                    for key, value in metrics.items():
                        self._sums[key] = value if key not in self._sums else self._sums[key] + value
                    self._step += 1
                advance(take)
                if pos + take < chunk:
                    self._pending[1] = pos + take
                    continue
                self._pending = None
                means = {k: float((v / chunk).cpu().numpy().astype(np.float64)[0]) for k, v in self._sums.items()}
                self._sums = {}
                check_finite(self.name, f"in the {chunk} updates up to update {self._step}", means, self.core.named_parameters())
                self.last_metrics = means
                collapsed = self._watch(means)
                if callbacks.on_point(self, self._step, means) or collapsed:
                    if collapsed:
                        self._take_choice()
                    break

    def _watch(self, means: dict[str, float]) -> bool:
        """Feed the collapse detector; True when it fires and ``early_stop`` asks to stop."""
        if self.detector is None:
            return False
        self.detector.update(self._step, means[self.detector.key], snapshot=lambda: self.core.policy_state(0))
        if getattr(self.config, "early_stop", False) and self.detector.collapsed:
            log.info("collapse detected at step %d (onset %s); stopping", self._step, self.detector.onset)
            self.stopped = True
        return self.stopped

    def _take_choice(self) -> None:
        choice = self.detector.choice()
        if choice is not None:
            self.core.load_policy_state(0, choice[1])
            self.choice = f"step {choice[0]} (the collapse detector's choice; onset at {self.detector.onset})"

    @property
    def policy(self):
        policy = self.core.policy(0)
        policy.meta.update({"algorithm": self.name, "steps": self._step, "checkpoint": self.choice, "seed": self.seed})
        return policy

    def schedule(self):
        from moma.training.driver import Schedule

        c = self.config
        return Schedule(total=c.steps, eval_every=c.eval_every, eval_episodes=c.eval_episodes, eval_seed=c.eval_seed,
                        checkpoint_every=c.checkpoint_every)

    def final_metrics(self) -> dict[str, float]:
        return dict(self.last_metrics)

    def state_dict(self) -> dict[str, Any]:
        return {"core": self.core.state_dict(), "step": self._step, "pending": self._pending, "sums": self._sums,
                "last_metrics": self.last_metrics, "stopped": self.stopped, "choice": self.choice,
                "detector": None if self.detector is None else self.detector.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.core.load_state_dict(state["core"])
        self._step, self._pending, self._sums = int(state["step"]), state["pending"], dict(state["sums"])
        if self.device.type != "cpu":  # a state file is loaded on the CPU (moma.training.state)
            self._sums = {k: v.to(self.device) for k, v in self._sums.items()}
            if self._pending is not None:
                self._pending[0] = {k: v.to(self.device) for k, v in self._pending[0].items()}
        self.last_metrics, self.stopped, self.choice = dict(state["last_metrics"]), bool(state["stopped"]), state["choice"]
        if self.detector is not None and state.get("detector") is not None:
            self.detector.load_state_dict(state["detector"])
