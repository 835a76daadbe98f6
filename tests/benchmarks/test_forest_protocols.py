"""benchmarks/forest_protocols.py: the two labelling protocols of the notebook re-implementation."""

import importlib.util
import math
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "forest_protocols.py"


def _module():
    spec = importlib.util.spec_from_file_location("forest_protocols", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_protocols_differ_only_in_the_demonstration_labels():
    fp = _module()
    authors = fp.Notebook(5, "authors").demonstrations(2, np.random.default_rng(0))
    corrected = fp.Notebook(5, "corrected").demonstrations(2, np.random.default_rng(0))
    np.testing.assert_array_equal(authors[0], corrected[0])  # the same flights
    states, labels = corrected
    np.testing.assert_array_equal(authors[1][:, 0], states[:, 2])  # authors: each state's own heading
    # corrected: the heading flown from each state, i.e. the next state's heading within a flight
    starts = np.nonzero((states[:, 0] == 50.0) & (states[:, 1] == 0.0))[0]
    first_flight = slice(starts[0], starts[1])
    np.testing.assert_allclose(labels[first_flight][:-1, 0], states[first_flight][1:, 2])
    # the start has a tree dead ahead: the demonstrator swerves there, the authors' label does not
    assert abs(labels[0, 0] - math.pi / 2) > math.pi / 4 and authors[1][0, 0] == math.pi / 2
    assert (states[starts[1] - 1, 1] >= 100) and (states[-1, 1] >= 100)  # successful flights only


def test_seed_ranges():
    fp = _module()
    assert fp.seed_range("0-3") == [0, 1, 2, 3] and fp.seed_range("7") == [7]


def test_labels_and_bc_term_can_be_set_apart_from_the_protocol():
    fp = _module()
    shifted = fp.Notebook(5, "corrected", labels="headings")
    assert (shifted.labels, shifted.bc) == ("headings", "per-sample")
    assert (fp.Notebook(5, "authors").labels, fp.Notebook(5, "authors").bc) == ("headings", "broadcast")
    states, labels = shifted.demonstrations(1, np.random.default_rng(0))
    np.testing.assert_array_equal(labels[:, 0], states[:, 2])
    for bad in ({"protocol": "paper"}, {"labels": "next"}, {"bc": "mean"}):
        try:
            fp.Notebook(5, **{"protocol": "authors", **bad})
        except ValueError as err:
            assert "expected" in str(err)
        else:
            raise AssertionError(f"{bad} was accepted")
