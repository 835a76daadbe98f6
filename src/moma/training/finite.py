"""Stopping a learner whose numbers stopped being numbers.

A loss or a weight that becomes NaN or infinite never comes back: every later update, evaluation
and checkpoint would carry it. The learners check at their points (the ends of the offline
learners' chunks, of the interactive learners' rounds), not at every update: one ``isfinite``
per metric and per parameter tensor a chunk, which costs nothing measurable against the chunk's
updates. A failed check raises ``Diverged`` *before* the point's callbacks run, so neither the
non-finite metrics nor a checkpoint of the broken state is written: the run's last checkpoint
is the last good state, and the error names the step and the quantity.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np
import torch

from moma.errors import MomaError

_ADVICE = "training stopped there, before any checkpoint of it; lower the learning rate, or look at the data"


class Diverged(MomaError, FloatingPointError):
    """A learner's loss, metric or parameter became NaN or infinite: names the step and the quantity."""


def check_finite(who: str, where: str, metrics: Mapping[str, object] = {},
                 parameters: Iterable[tuple[str, torch.Tensor]] = ()) -> None:
    """Raise ``Diverged`` for the first non-finite entry of ``metrics`` (floats, or arrays of the
    stacked networks' values) or of ``parameters`` (name, tensor), saying ``who`` and ``where``
    ("at update 500", "in round 3")."""
    for key, value in metrics.items():
        array = np.asarray(value, dtype=np.float64)
        if not np.isfinite(array).all():
            bad = array.reshape(-1)[~np.isfinite(array.reshape(-1))][0]
            which = "" if array.ndim == 0 else f" (network {int(np.flatnonzero(~np.isfinite(array.reshape(-1)))[0])})"
            raise Diverged(f"{who}: {key} is {_show(bad)}{which} {where}; {_ADVICE}")
    with torch.no_grad():
        tensors = [(name, tensor) for name, tensor in parameters if tensor is not None]
        if not tensors or bool(torch.stack([torch.isfinite(t).all() for _, t in tensors]).all()):
            return  # one synchronisation for all of them; the loop below only names the culprit
        for name, tensor in tensors:
            if not bool(torch.isfinite(tensor).all()):
                count = int((~torch.isfinite(tensor)).sum())
                raise Diverged(f"{who}: parameter {name} holds {count} non-finite value{'s' if count != 1 else ''} "
                               f"of {tensor.numel()} {where}; {_ADVICE}")


def _show(value: float) -> str:
    return "NaN" if math.isnan(value) else ("inf" if value > 0 else "-inf")
