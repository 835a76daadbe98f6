"""moma.training: the learner interface and the one training driver beneath every algorithm.

- ``Learner``: the shape of all eight algorithms (``learn(n)``, ``policy``, ``save``/``load``);
- ``Callback``: hooks a learner calls at its points;
- ``train``: evaluation, checkpoints, metrics, progress and exact resume in a run folder;
- ``RunFolder``: that folder; ``moma.training.state``: saving state that loads without unpickling.
"""

from moma.training.driver import Schedule, TrainResult, train
from moma.training.learner import Callback, CallbackList, Learner
from moma.training.run import RunFolder

__all__ = ["Callback", "CallbackList", "Learner", "RunFolder", "Schedule", "TrainResult", "train"]
