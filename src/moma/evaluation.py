"""J(pi): the mean return over N episodes with recorded seeds, and the expert-normalised score.

Episodes run through ``moma.rollout.run_episodes`` on several copies at once (one batched policy
call per step), episode k seeded ``seed + k``, so 10 episodes cost far less than 10 times one and
the numbers do not depend on the number of copies.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from moma.rollout import run_episodes

# Evaluation seeds start far from the seeds used to collect demonstrations (0, 1, ...), so a
# learner is never scored on the very episodes it imitated.
DEFAULT_EVAL_SEED = 1_000_000


@dataclass(frozen=True)
class EvalResult:
    env_id: str
    returns: tuple[float, ...]
    lengths: tuple[int, ...]
    seeds: tuple[int, ...]
    expert_return: float | None = None
    random_return: float | None = None

    @property
    def n(self) -> int:
        return len(self.returns)

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns, ddof=1)) if self.n > 1 else 0.0

    @property
    def stderr(self) -> float:
        return self.std / np.sqrt(self.n) if self.n > 1 else 0.0

    @property
    def normalized(self) -> float | None:
        """(J - J_random) / (J_expert - J_random) when both references are known, else
        J / J_expert when only the expert's is and it is positive (1.0: the expert's return).
        None otherwise: a ratio to a negative return (Pendulum) would mislead."""
        if self.expert_return is None:
            return None
        if self.random_return is not None and self.expert_return != self.random_return:
            return (self.mean - self.random_return) / (self.expert_return - self.random_return)
        return self.mean / self.expert_return if self.expert_return > 0 else None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(mean=self.mean, std=self.std, stderr=self.stderr, normalized=self.normalized, n=self.n)
        return d

    def __str__(self) -> str:
        text = f"J = {self.mean:.1f} +- {self.stderr:.1f} (std {self.std:.1f}, {self.n} episodes, {self.env_id})"
        if self.normalized is not None:
            text += f", {100 * self.normalized:.0f}% of the expert's {self.expert_return:g}"
        return text


def evaluate(
    policy: Any,
    env: Any,
    n_episodes: int = 10,
    seed: int = DEFAULT_EVAL_SEED,
    n_envs: int | None = None,
    deterministic: bool = True,
    expert_return: float | None = None,
    random_return: float | None = None,
    actor_obs: str | None = None,
    env_kwargs: dict | None = None,
    progress=None,
) -> EvalResult:
    """Evaluate any actor (moma policy or expert, SB3 model, callable) over ``n_episodes``.

    ``env``: an id (with ``env_kwargs``), a ``gymnasium.Env`` instance (its episodes then run one
    after the other on it, and it stays open) or a factory; see ``moma.envs.as_env_source``.
    ``expert_return`` defaults to the paper's expert return for the environment when known."""
    from moma.envs import as_env_source, env_info

    source = as_env_source(env, **(env_kwargs or {}))
    if expert_return is None and env_info(source) is not None:
        expert_return = env_info(source).expert_return
    episodes = run_episodes(
        policy,
        source,
        n_episodes,
        seed=seed,
        n_envs=n_envs,
        deterministic=deterministic,
        actor_obs=actor_obs,
        progress=progress,
    )
    return EvalResult(
        env_id=str(source),
        returns=tuple(float(e.ret) for e in episodes),
        lengths=tuple(len(e.trajectory) for e in episodes),
        seeds=tuple(int(e.trajectory.meta["seed"]) for e in episodes),
        expert_return=expert_return,
        random_return=random_return,
    )
