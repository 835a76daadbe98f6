"""Demonstration data: validated trajectories, datasets, formats and minibatches."""

from moma.data.dataset import ActionScaler, Dataset, MinibatchSampler, Normalizer, Transitions
from moma.data.formats import FORMAT_VERSION, load_demos, save_demos
from moma.data.rounds import Aggregate, RoundData
from moma.data.trajectory import Trajectory, check_against_spaces

__all__ = [
    "ActionScaler",
    "Aggregate",
    "Dataset",
    "FORMAT_VERSION",
    "MinibatchSampler",
    "Normalizer",
    "RoundData",
    "Trajectory",
    "Transitions",
    "check_against_spaces",
    "load_demos",
    "save_demos",
]
