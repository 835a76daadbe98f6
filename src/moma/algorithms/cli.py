"""``moma train ALGO``: one subcommand per algorithm.

Each algorithm module in ``ALGORITHMS`` provides ``register_cli(subparsers)`` adding its own
``moma train <name>`` parser (options from its Config's fields and their help); a module that is
not written yet is left out of the list shown by ``moma train --help``.
"""

from __future__ import annotations

import importlib

ALGORITHMS = ["bc", "advil", "valuedice", "gail", "sqil", "adril", "dagger", "daequil"]


def register(sub) -> None:
    p = sub.add_parser("train", help="train an imitation learner", description="Train an imitation learner.")
    s = p.add_subparsers(dest="algorithm", metavar="ALGORITHM", required=True)
    for name in ALGORITHMS:
        try:
            module = importlib.import_module(f"moma.algorithms.{name}")
        except ModuleNotFoundError as err:
            if err.name == f"moma.algorithms.{name}":
                continue
            raise
        module.register_cli(s)
