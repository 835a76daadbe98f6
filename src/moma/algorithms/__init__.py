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
from collections.abc import Mapping
from typing import TYPE_CHECKING, Iterator

from moma import learners as _registry


class _Learners(Mapping):
    """name -> (module, class) of every registered learner (``moma.learners``: the eight below
    first, then those registered or installed), read live, importing none of them."""

    def __getitem__(self, name: str) -> tuple[str, str]:
        if name not in _registry.learner_names():
            raise KeyError(name)
        module, _, cls = _registry.learner_target(name).partition(":")
        return module, cls

    def __iter__(self) -> Iterator[str]:
        return iter(_registry.learner_names())

    def __len__(self) -> int:
        return len(_registry.learner_names())

    def __repr__(self) -> str:
        return f"LEARNERS({dict(self)!r})"


#: name -> (module, class), in the order ``moma train --help`` lists them (``moma.learners``)
LEARNERS: Mapping[str, tuple[str, str]] = _Learners()
_BY_CLASS = {cls: (module, cls) for module, _, cls in (t.partition(":") for t in _registry.BUILTIN.values())}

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
    """The learner class registered as ``name`` (``"bc"``, ..., ``"daequil"``, or one registered
    with ``moma.register_learner`` or installed through the ``moma.learners`` entry points)."""
    return _registry.get_learner(name)


def __getattr__(attr: str):
    if attr in _BY_CLASS:
        module, cls = _BY_CLASS[attr]
        return getattr(importlib.import_module(module), cls)
    raise AttributeError(f"module 'moma.algorithms' has no attribute {attr!r}")


__all__ = ["LEARNERS", "get_learner", *_BY_CLASS]
