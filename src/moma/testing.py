"""Checks for learners of your own: ``check_learner`` runs the contract every moma learner keeps.

::

    from moma.testing import check_learner

    check_learner(MyVariant, "Pendulum-v1", demos=demos, config=MyVariant.Config(...), steps=200)

It raises ``LearnerCheckFailed`` naming the check and the first thing that differs, and returns
what it checked. Every built-in learner passes it (tests/test_testing.py); a variant that passes
it trains, saves, loads and resumes through ``moma.train`` and ``moma train`` as they do.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from moma.training import Callback, train


class LearnerCheckFailed(AssertionError):
    """A learner broke the contract of ``check_learner`` (the message says which part, and where)."""


class Recorder(Callback):
    """Every point's metrics as a row of ``metrics.jsonl`` holds them: keys under ``train/`` unless
    they name their own prefix, NaN as None, points without metrics left out."""

    def __init__(self):
        self.rows: list[dict[str, Any]] = []

    def on_point(self, learner, step, metrics):
        if metrics:
            self.rows.append({"step": step, **{k if "/" in k else f"train/{k}": (None if v != v else float(v))
                                               for k, v in metrics.items()}})


def learning_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows without ``moma.train``'s evaluation rows (``eval/``) and without timings (``time``, ``time/``)."""
    return [{k: v for k, v in r.items() if k != "time" and not k.startswith("time/")} for r in rows
            if not any(k.startswith("eval/") for k in r)]


def first_difference(a: Any, b: Any, where: str = "state") -> str | None:
    """Where nested state ``a`` and ``b`` first differ (tensors and arrays exactly, NaN equal to
    NaN), or None when they are the same."""
    import torch

    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)):
            return f"{where}: a tensor and a {type(b if isinstance(a, torch.Tensor) else a).__name__}"
        a, b = a.detach().cpu().numpy(), b.detach().cpu().numpy()
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape or a.dtype != b.dtype:
            return f"{where}: {a.dtype}{list(a.shape)} vs {b.dtype}{list(b.shape)}"
        same = np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
        return None if same else f"{where}: values differ (largest gap {_gap(a, b)})"
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return f"{where}: keys {sorted(map(str, set(a) ^ set(b)))} in one only"
        for k in a:
            found = first_difference(a[k], b[k], f"{where}[{k!r}]")
            if found:
                return found
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return f"{where}: lengths {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            found = first_difference(x, y, f"{where}[{i}]")
            if found:
                return found
        return None
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    return None if a == b else f"{where}: {a!r} vs {b!r}"


def _gap(a: np.ndarray, b: np.ndarray) -> str:
    try:
        return f"{float(np.nanmax(np.abs(a.astype(np.float64) - b.astype(np.float64)))):.3g}"
    except (TypeError, ValueError):
        return "not numeric"


def _require(ok: bool, check: str, message: str) -> None:
    if not ok:
        raise LearnerCheckFailed(f"{check}: {message}")


class _Cut(KeyboardInterrupt):
    """The interruption of the resume check (a Ctrl-C of the user's is not caught)."""


class _CutAfterCheckpoint(Callback):
    def __init__(self, run_dir: Path, total: int):
        self.run_dir, self.total = run_dir, total

    def on_point(self, learner, step, metrics):
        if step < self.total and (self.run_dir / "checkpoint.pt").exists():
            raise _Cut


def check_learner(cls: type, env: Any, *, demos: Any = None, expert: Any = None, config: Any = None,
                  steps: int | None = None, seed: int = 0, workdir: str | Path | None = None) -> dict[str, Any]:
    """Check that learner class ``cls`` keeps moma's contract, on ``env`` with the inputs it needs
    (``demos``, ``expert``) and ``config`` (keep it tiny), over ``steps`` of its unit (default:
    the config's length):

    - smoke: ``learn(steps)`` runs, reaches ``steps`` and gives a policy whose actions are finite;
    - save and load: ``cls.load`` of ``save`` gives the same class, step and ``state_dict``;
    - determinism from a seed: two learners built and trained with one seed end with the same
      ``state_dict``;
    - the metrics contract: the points' metrics seen by a callback of the plain ``learn`` are the
      rows ``moma.train`` writes to ``metrics.jsonl`` (apart from evaluations and timings);
    - exact resume: a ``moma.train`` run interrupted right after a checkpoint and started again on
      its folder ends with the ``state_dict``, evaluations and metrics of an uninterrupted one.
      Everything that decides later updates must therefore be in ``state_dict``. The checkpoints
      are the learner's own schedule's where one falls inside the run, else one is asked for
      halfway (online learners make that point an environment boundary of its own).

    ``workdir``: where the runs go (default: a temporary folder, removed after). Returns what was
    checked: the steps, the number of points, the checkpoint interval. Raises ``LearnerCheckFailed``.
    """
    if workdir is None:
        with tempfile.TemporaryDirectory() as tmp:
            return check_learner(cls, env, demos=demos, expert=expert, config=config, steps=steps, seed=seed, workdir=tmp)
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)

    def build():
        return cls(env, demos=demos, expert=expert, config=config, seed=seed)

    # -- smoke --------------------------------------------------------------------------------------
    plain = build()
    schedule = plain.schedule()
    n = schedule.total if steps is None else int(steps)
    _require(n > 0, "smoke", f"steps must be positive, got {n}")
    recorder = Recorder()
    plain.learn(n, callbacks=[recorder])
    _require(plain.step >= n, "smoke", f"learn({n}) left the learner at step {plain.step}")
    from moma.envs import make_env

    obs, _ = make_env(plain.env_id).reset(seed=seed)
    action, _ = plain.policy.predict(obs[None], deterministic=True)
    _require(np.all(np.isfinite(np.asarray(action, dtype=np.float64))), "smoke", f"the policy's action is not finite: {action}")
    _require(bool(recorder.rows), "metrics", "no point gave any metrics")

    # -- save and load ------------------------------------------------------------------------------
    again_inputs = {"expert": expert} if expert is not None and not isinstance(expert, str) else {}
    if not isinstance(env, str):
        again_inputs["env"] = env
    saved = plain.state_dict()  # what the file holds (building the policy of a save may draw random numbers)
    again = cls.load(plain.save(work / "learner.zip"), **again_inputs)
    _require(type(again) is cls, "save and load", f"load gave a {type(again).__qualname__}")
    _require(again.step == plain.step, "save and load", f"step {again.step} after load, {plain.step} before")
    diff = first_difference(again.state_dict(), saved)
    _require(diff is None, "save and load", f"the loaded learner's state differs at {diff}")
    action_again, _ = again.policy.predict(obs[None], deterministic=True)
    _require(np.array_equal(action, action_again), "save and load", "the loaded policy acts differently")

    # -- determinism -------------------------------------------------------------------------------
    twin = build().learn(n)
    diff = first_difference(twin.state_dict(), saved)
    _require(diff is None, "determinism", f"two learners of one seed end in different states, at {diff}")

    # -- the metrics contract -----------------------------------------------------------------------
    from moma.logging import read_metrics

    quick = dict(steps=n, eval_episodes=1, verbose=False)
    whole = train(build(), run_dir=work / "whole", **quick)
    written = read_metrics(work / "whole")
    _require(learning_rows(recorder.rows) == learning_rows(written), "metrics",
             f"a callback of learn saw {len(recorder.rows)} rows, moma.train wrote {len(learning_rows(written))} "
             "learning rows, and they differ: a learner's metrics go out through its points only")

    # -- exact resume through a checkpoint ----------------------------------------------------------
    every = schedule.checkpoint_every
    if not 0 < every < n:
        every = max(1, n // 2)
        whole = train(build(), run_dir=work / "whole-checkpointed", checkpoint_every=every, **quick)
    cut_dir = work / "cut"
    try:
        train(build(), run_dir=cut_dir, checkpoint_every=every, callbacks=[_CutAfterCheckpoint(cut_dir, n)], **quick)
    except _Cut:
        pass
    else:
        raise LearnerCheckFailed(f"exact resume: no checkpoint was taken before step {n} (checkpoint_every={every})")
    resumed = train(build(), run_dir=cut_dir, checkpoint_every=every, **quick)
    diff = first_difference(resumed.learner.state_dict(), whole.learner.state_dict())
    _require(diff is None, "exact resume", f"the resumed run ends in another state than the uninterrupted one, at {diff}")
    _require([e["returns"] for e in resumed.evals] == [e["returns"] for e in whole.evals], "exact resume",
             "the resumed run's evaluations differ from the uninterrupted run's")
    _require(learning_rows(read_metrics(cut_dir)) == learning_rows(read_metrics(whole.run_dir)), "exact resume",
             "the resumed run's metrics.jsonl differs from the uninterrupted run's")
    return {"steps": n, "points": len(recorder.rows), "checkpoint_every": every}


__all__ = ["LearnerCheckFailed", "Recorder", "check_learner", "first_difference", "learning_rows"]
