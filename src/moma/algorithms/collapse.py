"""AdVIL's collapse detector: an early stop that needs no environment.

The supplementary (C.3) warns that AdVIL trained too long collapses, and that the collapse
"can easily be caught by watching for sudden and large fluctuations in policy loss after a long
period of steady decreases". This module makes that check precise:

- the input is the policy-loss curve as the trainer logs it (means over chunks of updates);
- the typical size of a change between consecutive points, sigma, is estimated robustly (1.4826
  x the median absolute change) over the curve so far, after a warm-up;
- a point is a *spike* when it lies more than ``threshold`` x sigma away from the local level
  (the median of the ``window`` points before it), so one outlier is one spike;
- the curve has *collapsed* when ``n_spikes`` spikes fall within ``window`` consecutive points;
  the onset is the first of them. One outlier alone is not a collapse.
- while the curve is healthy, each point at a new running minimum of the loss is a *candidate*;
  the detector keeps the last few candidates' snapshots, and its choice after a collapse is the
  latest candidate at least ``margin`` points before the onset (the last iterate otherwise).

``CollapseDetector.replay(values)`` runs it over a recorded curve, which is how it is tested on
synthetic curves and compared with evaluated checkpoints after a run.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np


@dataclass(frozen=True)
class CollapseConfig:
    warmup: int = 20  # points ignored at the start (the loss falls fast there)
    threshold: float = 8.0  # a spike moves more than this many robust sigmas
    n_spikes: int = 2  # spikes within ``window`` points that make a collapse
    window: int = 10
    margin: int = 2  # the chosen snapshot lies at least this many points before the onset
    keep: int = 8  # candidate snapshots kept in memory


class CollapseDetector:
    """Feed it ``update(step, value)`` after each logged chunk; read ``collapsed``, ``onset``."""

    def __init__(self, config: CollapseConfig = CollapseConfig(), key: str = "pi_loss"):
        self.config = config
        self.key = key
        self.steps: list[int] = []
        self.values: list[float] = []
        self.spikes: list[int] = []  # indices of spike points
        self.collapsed = False
        self.onset: int | None = None  # step of the first spike of the collapse
        self._onset_index: int | None = None
        self._best_value = np.inf
        self._candidates: deque[tuple[int, int, Any]] = deque(maxlen=config.keep)  # (index, step, snapshot)
        self._last_candidate = False

    # -- the curve ---------------------------------------------------------------------------
    def sigma(self) -> float:
        """Robust scale of consecutive changes after the warm-up (NaN until there are enough)."""
        v = np.asarray(self.values[self.config.warmup :], dtype=np.float64)
        if len(v) < 4:
            return float("nan")
        d = np.abs(np.diff(v))
        return float(1.4826 * np.median(d)) + 1e-12

    def update(self, step: int, value: float, snapshot: Callable[[], Any] | None = None) -> bool:
        """Add a point; returns True when this point completes a collapse."""
        cfg = self.config
        i = len(self.values)
        sigma = self.sigma()  # from the points before this one
        self.steps.append(int(step))
        self.values.append(float(value))
        self._last_candidate = False
        if self.collapsed or not np.isfinite(value):
            if not np.isfinite(value) and not self.collapsed:
                self._collapse(i)
                return True
            return False
        # The local level: the median of the previous ``window`` points (robust to an outlier).
        level = float(np.median(self.values[max(cfg.warmup, i - cfg.window) : i])) if i > cfg.warmup + 2 else None
        if level is not None and np.isfinite(sigma) and abs(value - level) > cfg.threshold * sigma:
            self.spikes.append(i)
            recent = [j for j in self.spikes if j > i - cfg.window]
            if len(recent) >= cfg.n_spikes:
                self._collapse(recent[0])
                return True
            return False
        recent_spike = bool(self.spikes) and self.spikes[-1] > i - cfg.window
        if value < self._best_value and not recent_spike:
            self._best_value = value
            self._last_candidate = True
            if snapshot is not None:
                self._candidates.append((i, int(step), snapshot()))
        return False

    def _collapse(self, index: int) -> None:
        self.collapsed = True
        self._onset_index = index
        self.onset = self.steps[index]

    def is_candidate(self, step: int) -> bool:
        """Whether the point just added at ``step`` is a candidate (healthy, new lowest loss)."""
        return self._last_candidate and bool(self.steps) and self.steps[-1] == step

    def choice(self) -> tuple[int, Any] | None:
        """(step, snapshot) the detector picks: after a collapse the latest candidate at least
        ``margin`` points before the onset; without one, None (keep the last iterate)."""
        if not self.collapsed:
            return None
        limit = self._onset_index - self.config.margin
        for index, step, snap in reversed(self._candidates):
            if index <= limit:
                return step, snap
        return None

    def chosen_step(self) -> int | None:
        """The step ``choice`` would return, from the whole curve (also when snapshots were not
        kept): the last candidate point at least ``margin`` points before the onset."""
        if not self.collapsed:
            return None
        return self._candidate_steps_before(self._onset_index - self.config.margin)

    def _candidate_steps_before(self, limit: int) -> int | None:
        best, chosen = np.inf, None
        spikes = set(self.spikes)
        last_spike = -10**9
        for i, v in enumerate(self.values[: limit + 1]):
            if i in spikes:
                last_spike = i
                continue
            if v < best and last_spike <= i - self.config.window:
                best, chosen = v, self.steps[i]
        return chosen

    # -- persistence and replay ------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"steps": list(self.steps), "values": list(self.values), "spikes": list(self.spikes),
                "collapsed": self.collapsed, "onset_index": self._onset_index, "best": self._best_value,
                "candidates": list(self._candidates)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.steps, self.values, self.spikes = list(state["steps"]), list(state["values"]), list(state["spikes"])
        self.collapsed, self._onset_index = bool(state["collapsed"]), state["onset_index"]
        self.onset = None if self._onset_index is None else self.steps[self._onset_index]
        self._best_value = float(state["best"])
        self._candidates = deque(state["candidates"], maxlen=self.config.keep)

    @classmethod
    def replay(cls, values: Sequence[float], steps: Sequence[int] | None = None,
               config: CollapseConfig = CollapseConfig()) -> "CollapseDetector":
        """Run the detector over a recorded curve (steps default to 0, 1, 2, ...)."""
        det = cls(config)
        steps = range(len(values)) if steps is None else steps
        for s, v in zip(steps, values):
            det.update(int(s), float(v))
            if det.collapsed:
                break
        return det
