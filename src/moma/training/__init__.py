"""moma.training: the learner interface and the one training driver beneath every algorithm.

- ``Learner``: the shape of all eight algorithms (``learn(n)``, ``policy``, ``save``/``load``);
- ``Callback``: hooks a learner calls at its points, the only way its metrics go out;
- ``MetricsWriter``, ``JSONLinesWriter``, ``TensorBoardWriter``, ``WandbWriter``: callbacks that
  write them (``moma.training.writers``), for a plain ``learn`` as for ``train``;
- ``train``: evaluation, checkpoints, metrics, progress and exact resume in a run folder;
- ``RunFolder``: that folder; ``moma.training.state``: saving state that loads without unpickling.
"""

from moma.training.driver import Schedule, TrainResult, train
from moma.training.learner import Callback, CallbackList, Learner
from moma.training.run import RunFolder
from moma.training.writers import JSONLinesWriter, MetricsWriter, TensorBoardWriter, WandbWriter

__all__ = ["Callback", "CallbackList", "JSONLinesWriter", "Learner", "MetricsWriter", "RunFolder", "Schedule",
           "TensorBoardWriter", "TrainResult", "WandbWriter", "train"]
