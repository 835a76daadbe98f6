"""Where moma looks for files it does not ship: the paper's released experts and demonstrations.

``MOMA_PAPER_EXPERTS`` names the folder; otherwise moma looks for ``shared/data/paper-experts``
beside (or above) the current folder and the source checkout. Users without the folder can still
do everything with experts and demonstrations moma makes itself.
"""

from __future__ import annotations

import os
from pathlib import Path


def paper_experts_dir() -> Path | None:
    env = os.environ.get("MOMA_PAPER_EXPERTS")
    if env:
        path = Path(env)
        return path if path.is_dir() else None
    here = Path(__file__).resolve()
    for base in [Path.cwd(), *Path.cwd().parents, *here.parents]:
        for candidate in (base / "shared" / "data" / "paper-experts", base / "../shared/data/paper-experts"):
            if candidate.is_dir():
                return candidate.resolve()
    return None


def cache_dir() -> Path:
    """moma's cache (trained demo experts): ``MOMA_CACHE`` or ~/.cache/moma."""
    return Path(os.environ.get("MOMA_CACHE", Path.home() / ".cache" / "moma"))
