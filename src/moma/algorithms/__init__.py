"""moma.algorithms: the paper's algorithms and baselines, each a ``moma.training.Learner``.

=========  ==========  =======================  ==================================
name       family      learns from              its steps (``learn(n)``)
=========  ==========  =======================  ==================================
bc         offline     demos                    gradient updates
valuedice  offline     demos                    gradient updates
advil      offline     demos                    gradient updates
gail       online      demos + the environment  environment steps
sqil       online      demos + the environment  environment steps
adril      online      demos + the environment  environment steps
dagger     interactive an expert + the env      rounds
daequil    interactive an expert + the env      rounds
=========  ==========  =======================  ==================================

The classes load lazily (``moma.algorithms.BC`` imports ``moma.algorithms.bc`` when first used),
so importing moma does not import Stable-Baselines3.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from moma.errors import ConfigError

#: name -> (module, class), in the order ``moma train --help`` lists them
LEARNERS: dict[str, tuple[str, str]] = {
    "bc": ("moma.algorithms.bc", "BC"),
    "valuedice": ("moma.algorithms.valuedice", "ValueDICE"),
    "advil": ("moma.algorithms.advil", "AdVIL"),
    "gail": ("moma.algorithms.gail", "GAIL"),
    "sqil": ("moma.algorithms.sqil", "SQIL"),
    "adril": ("moma.algorithms.adril", "AdRIL"),
    "dagger": ("moma.algorithms.dagger", "DAgger"),
    "daequil": ("moma.algorithms.daequil", "DAeQuIL"),
}
_BY_CLASS = {cls: (module, cls) for module, cls in LEARNERS.values()}

if TYPE_CHECKING:  # pragma: no cover
    from moma.algorithms.adril import AdRIL
    from moma.algorithms.advil import AdVIL
    from moma.algorithms.bc import BC
    from moma.algorithms.daequil import DAeQuIL
    from moma.algorithms.dagger import DAgger
    from moma.algorithms.gail import GAIL
    from moma.algorithms.sqil import SQIL
    from moma.algorithms.valuedice import ValueDICE


def get_learner(name: str):
    """The learner class of algorithm ``name`` (``"bc"``, ..., ``"daequil"``)."""
    try:
        module, cls = LEARNERS[name]
    except KeyError:
        raise ConfigError(f"no algorithm named {name!r}; known: {', '.join(LEARNERS)}") from None
    return getattr(importlib.import_module(module), cls)


def __getattr__(attr: str):
    if attr in _BY_CLASS:
        module, cls = _BY_CLASS[attr]
        return getattr(importlib.import_module(module), cls)
    raise AttributeError(f"module 'moma.algorithms' has no attribute {attr!r}")


__all__ = ["LEARNERS", "get_learner", *_BY_CLASS]
