"""moma: MOment MAtching, game-theoretic imitation learning.

The algorithms of "Of Moments and Matching" (Swamy et al., ICML 2021), their baselines, and an
exact tabular toolkit for the paper's theory. The library's face::

    import moma

    expert = moma.train_expert("CartPole-v1", "experts/cartpole")          # PPO, RL Zoo settings
    demos = moma.collect_demos(expert, "CartPole-v1", n_trajectories=10, seed=0)
    learner = moma.BC("CartPole-v1", demos=demos, config=moma.BC.Config(steps=2_000), seed=0)
    learner.learn(2_000)
    print(moma.evaluate(learner.policy, "CartPole-v1"))

Every algorithm (``BC``, ``ValueDICE``, ``AdVIL``, ``GAIL``, ``SQIL``, ``AdRIL``, ``DAgger``,
``DAeQuIL``) is a ``moma.training.Learner``; ``moma.train`` runs one in a folder with evaluations,
checkpoints and exact resume; ``moma.register_learner`` adds a variant of your own to them (its
name then works in ``moma train``, ``moma.get_learner`` and ``moma.load_learner``), and
``moma.testing.check_learner`` checks it. Names load lazily: ``import moma`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

_EXPORTS = {
    # the learners
    "BC": "moma.algorithms.bc", "ValueDICE": "moma.algorithms.valuedice", "AdVIL": "moma.algorithms.advil",
    "GAIL": "moma.algorithms.gail", "SQIL": "moma.algorithms.sqil", "AdRIL": "moma.algorithms.adril",
    "DAgger": "moma.algorithms.dagger", "DAeQuIL": "moma.algorithms.daequil",
    "get_learner": "moma.algorithms",
    # the registry of learners (moma.learners): variants of your own, by name
    "register_learner": "moma.learners",
    # training
    "train": "moma.training", "Learner": "moma.training", "Callback": "moma.training", "TrainResult": "moma.training",
    "MetricsWriter": "moma.training", "JSONLinesWriter": "moma.training", "TensorBoardWriter": "moma.training",
    "WandbWriter": "moma.training",
    # data, experts, evaluation, policies
    "Dataset": "moma.data", "load_demos": "moma.data", "save_demos": "moma.data",
    "collect_demos": "moma.experts", "load_expert": "moma.experts", "train_expert": "moma.experts.train",
    "evaluate": "moma.evaluation", "load_policy": "moma.policies", "make_env": "moma.envs",
}

if TYPE_CHECKING:  # pragma: no cover
    from moma.algorithms import get_learner
    from moma.learners import register_learner
    from moma.algorithms.adril import AdRIL
    from moma.algorithms.advil import AdVIL
    from moma.algorithms.bc import BC
    from moma.algorithms.daequil import DAeQuIL
    from moma.algorithms.dagger import DAgger
    from moma.algorithms.gail import GAIL
    from moma.algorithms.sqil import SQIL
    from moma.algorithms.valuedice import ValueDICE
    from moma.data import Dataset, load_demos, save_demos
    from moma.envs import make_env
    from moma.evaluation import evaluate
    from moma.experts import collect_demos, load_expert
    from moma.experts.train import train_expert
    from moma.policies import load_policy
    from moma.training import (Callback, JSONLinesWriter, Learner, MetricsWriter, TensorBoardWriter, TrainResult,
                               WandbWriter, train)


def load_learner(path):
    """Any learner saved by ``Learner.save`` (its class is read from the file)."""
    from moma.training import Learner

    return Learner.load(path)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'moma' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_EXPORTS])


__all__ = ["__version__", "load_learner", *_EXPORTS]
