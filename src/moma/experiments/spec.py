"""A run specification and its content-derived id.

A ``RunSpec`` says everything that decides a training run's result: the trainer, the environment,
the data, how much of it, the seed and the config overrides. Its id is a readable prefix plus the
first 8 hex digits of the SHA-256 of its canonical JSON, so the same spec always maps to the same
folder of the store (that is how a sweep finds what it has already done) and any change to a
field, an override included, makes a new run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from typing import Any, Callable, Literal, Mapping

from moma.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One training run of a sweep.

    algorithm: name of a registered trainer (``moma.experiments.registry``), e.g. ``"bc"``.
    env: environment id, e.g. ``"HalfCheetahBulletEnv-v0"``.
    data: path of the demonstrations (None when the trainer makes its own or needs none).
    n_trajectories: how many expert trajectories to use (None: not a data-size sweep).
    seed: the run's seed; the trainer must get all its randomness from it.
    overrides: config fields to change from the algorithm's paper defaults (JSON values only).
    trusted: allow pickle-based data formats (SB3 zips, .pkl), which can run code when loaded:
        True for any file, or ``"sha256:<hex>"`` for the one file with that SHA-256 (how the
        paper's figures pin the authors' release, ``moma.paths.released_pin``).
    """

    algorithm: str
    env: str
    seed: int = 0
    data: str | None = None
    n_trajectories: int | None = None
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    trusted: bool | str = False

    def __post_init__(self) -> None:
        if not self.algorithm or not isinstance(self.algorithm, str):
            raise ConfigError(f"RunSpec.algorithm must be a non-empty string, got {self.algorithm!r}")
        if not self.env or not isinstance(self.env, str):
            raise ConfigError(f"RunSpec.env must be a non-empty string, got {self.env!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"RunSpec.seed must be an integer >= 0, got {self.seed!r}")
        if self.n_trajectories is not None and (
            isinstance(self.n_trajectories, bool)
            or not isinstance(self.n_trajectories, int)
            or self.n_trajectories < 1
        ):
            raise ConfigError(f"RunSpec.n_trajectories must be an integer >= 1 or None")
        if self.data is not None:
            object.__setattr__(self, "data", str(self.data))
        _check_json("RunSpec.overrides", self.overrides)
        # A plain, sorted dict: the spec is hashable by id, and equal specs compare equal.
        object.__setattr__(self, "overrides", json.loads(_canonical(dict(self.overrides))))

    def to_dict(self) -> dict[str, Any]:
        return {
            "algorithm": self.algorithm,
            "env": self.env,
            "seed": self.seed,
            "data": self.data,
            "n_trajectories": self.n_trajectories,
            "overrides": dict(self.overrides),
            "trusted": self.trusted,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RunSpec":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown RunSpec fields: {sorted(unknown)}")
        return cls(**d)

    @property
    def run_id(self) -> str:
        digest = hashlib.sha256(_canonical(self.to_dict()).encode("utf-8")).hexdigest()[:8]
        parts = [self.algorithm, self.env]
        if self.n_trajectories is not None:
            parts.append(f"n{self.n_trajectories}")
        parts.append(f"s{self.seed}")
        prefix = "-".join(_slug(p) for p in parts)
        return f"{prefix}-{digest}"

    def __hash__(self) -> int:
        return hash(self.run_id)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunSpec) and self.to_dict() == other.to_dict()


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "x"


def _check_json(where: str, value: Any) -> None:
    if value is None or isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {value!r} is not a finite number")
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_json(f"{where}[{i}]", item)
        return
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                raise ConfigError(f"{where}: key {key!r} is not a string")
            _check_json(f"{where}.{key}", item)
        return
    raise ConfigError(f"{where}: {type(value).__name__} is not a JSON value")


Scale = Literal["quick", "paper"]
SCALES: tuple[str, ...] = ("quick", "paper")
#: x axes of a figure. "n_trajectories" and "horizon" read x from the spec (n_trajectories, or
#: overrides["horizon"]) and y from each run's last evaluation; "env_steps" and "rounds" plot the
#: whole curve of evaluation points.
X_AXES = ("n_trajectories", "env_steps", "rounds", "horizon")
CURVE_AXES = ("env_steps", "rounds")



@dataclasses.dataclass(frozen=True)
class FigureSpec:
    """One figure of the paper: how to build its runs and how to draw them.

    name: the ``moma reproduce`` name.
    title: the plot title; description: one paragraph for the report.
    build_runs: scale ("quick" or "paper") -> the RunSpecs of the sweep.
    x_axis: one of ``X_AXES``; y_label: the y axis label.
    y_key: a key of the runs' final metrics to plot; None means the mean return of the last
        evaluation point (``ctx.record_eval``); curve figures always plot the evaluation points.
    expert: env -> the expert's return, the dashed line (absent: no line).
    paper: (env, line, x) -> the value the paper reports or shows at that point.
    paper_note: where the paper values come from (how exact they are).
    estimate_s: (spec, scale) -> seconds one run takes on this machine, before any is measured.
    line: spec -> the legend entry of its curve (default: the algorithm).
    """

    name: str
    title: str
    build_runs: Callable[[str], list[RunSpec]]
    x_axis: str
    estimate_s: Callable[[RunSpec, str], float]
    description: str = ""
    y_label: str = "J(π)"
    y_key: str | None = None
    expert: Mapping[str, float] = dataclasses.field(default_factory=dict)
    paper: Mapping[tuple[str, str, float], float] = dataclasses.field(default_factory=dict)
    paper_note: str = ""
    line: Callable[[RunSpec], str] = lambda spec: spec.algorithm

    def __post_init__(self) -> None:
        if self.x_axis not in X_AXES:
            raise ConfigError(f"figure {self.name!r}: x_axis must be one of {X_AXES}")

    def runs(self, scale: str) -> list[RunSpec]:
        if scale not in SCALES:
            raise ConfigError(f"scale must be one of {SCALES}, got {scale!r}")
        specs = self.build_runs(scale)
        ids = [s.run_id for s in specs]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"figure {self.name!r} ({scale}) repeats a run")
        return specs

    def trainers(self, scale: str = "paper") -> list[str]:
        return list(dict.fromkeys(s.algorithm for s in self.build_runs(scale)))

    def x_of(self, spec: RunSpec) -> float | None:
        """x of a run for the point figures (None for curve figures)."""
        if self.x_axis == "n_trajectories":
            return spec.n_trajectories
        if self.x_axis == "horizon":
            return spec.overrides.get("horizon")
        return None
