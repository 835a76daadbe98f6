"""The data of interactive imitation: one round's states with the learner's actions and the
expert's labels there (``RoundData``, frozen and validated), and every round kept (``Aggregate``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from moma.errors import ConfigError, DataError

@dataclass(frozen=True)
class RoundData:
    """The states of one round with the learner's actions and the expert's labels there.

    obs: (n, *obs_shape) what the learner saw; full_obs: (n, full_dim) the full state when the env
    exposes one (else None); learner_actions, expert_actions: (n, *act_shape) (discrete: (n,));
    round: the round's index; returns: the rollout episodes' returns (of the behaviour policy);
    beta: the probability with which the expert's action was executed at each step (1: the
    expert's own rollouts, whose labels are the executed actions); clipped_labels: how many of
    the expert's Box labels lay outside the action bounds and were clipped to them. Frozen:
    change a field with ``dataclasses.replace``, which checks it again.
    """

    obs: np.ndarray
    full_obs: np.ndarray | None
    learner_actions: np.ndarray | None
    expert_actions: np.ndarray
    round: int
    returns: np.ndarray
    beta: float = 0.0
    clipped_labels: int = 0

    def __post_init__(self):
        n = len(self.obs)
        for name in ("full_obs", "learner_actions", "expert_actions"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise DataError(f"round {self.round}: {name} has {len(value)} rows, obs has {n}")
        if not np.isfinite(np.asarray(self.obs, dtype=np.float64)).all():
            raise DataError(f"round {self.round}: non-finite observations")

    def __len__(self) -> int:
        return len(self.obs)

    def drop_first(self, k: int) -> "RoundData":
        """The round without its first ``k`` samples (the oldest: what a cap removes first)."""
        def cut(a):
            return None if a is None else a[k:]

        return RoundData(self.obs[k:], cut(self.full_obs), cut(self.learner_actions), self.expert_actions[k:],
                         self.round, self.returns, self.beta)

    def moment_obs(self, which: str) -> np.ndarray:
        """The states a discriminator reads: ``"full"`` (the full state when there is one) or ``"learner"``."""
        return self.full_obs if which == "full" and self.full_obs is not None else self.obs

    def state_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_state_dict(cls, d: dict) -> "RoundData":
        return cls(**d)


class Aggregate:
    """Every round's data, kept round by round, with an optional cap on the total number of samples.

    ``max_samples``: when the total exceeds it, the oldest samples of the oldest rounds after round
    0 are dropped first. Round 0 (the expert's own demonstrations, DAeQuIL's BC data) and the
    newest round (the one the algorithm is about to learn from) are kept whole, so the total may
    exceed the cap by less than their size. A round left empty is removed; each round keeps its
    index (``RoundData.round``) so DAeQuIL pairs it with its discriminator.
    """

    def __init__(self, max_samples: int | None = None):
        if max_samples is not None and max_samples < 1:
            raise ConfigError(f"max_samples must be at least 1 or None, got {max_samples}")
        self.max_samples = max_samples
        self.rounds: list[RoundData] = []

    def add(self, data: RoundData) -> None:
        if self.rounds and data.round <= self.rounds[-1].round:
            raise ValueError(f"round {data.round} added after round {self.rounds[-1].round}")
        self.rounds.append(data)
        self._enforce_cap()

    def _enforce_cap(self) -> None:
        if self.max_samples is None:
            return
        excess = self.n_samples - self.max_samples
        i = 1 if self.rounds and self.rounds[0].round == 0 else 0
        while excess > 0 and i < len(self.rounds) - 1:
            take = min(excess, len(self.rounds[i]))
            self.rounds[i] = self.rounds[i].drop_first(take)
            excess -= take
            if len(self.rounds[i]) == 0:
                del self.rounds[i]
            else:
                i += 1

    @property
    def n_samples(self) -> int:
        return sum(len(r) for r in self.rounds)

    @property
    def round_ids(self) -> list[int]:
        return [r.round for r in self.rounds]

    def get(self, round_id: int) -> RoundData:
        for r in self.rounds:
            if r.round == round_id:
                return r
        raise KeyError(f"round {round_id} is not in the aggregate (rounds {self.round_ids})")

    def concatenated(self) -> dict[str, np.ndarray]:
        """obs, expert_actions, round (per sample) over every round kept."""
        return {
            "obs": np.concatenate([r.obs for r in self.rounds]),
            "expert_actions": np.concatenate([r.expert_actions for r in self.rounds]),
            "round": np.concatenate([np.full(len(r), r.round) for r in self.rounds]),
        }

    def state_dict(self) -> dict:
        return {"max_samples": self.max_samples, "rounds": [r.state_dict() for r in self.rounds]}

    @classmethod
    def from_state_dict(cls, d: dict) -> "Aggregate":
        agg = cls(d["max_samples"])
        agg.rounds = [RoundData.from_state_dict(r) for r in d["rounds"]]
        return agg
