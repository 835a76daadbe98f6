"""Where moma looks for files it does not ship: the paper's released experts and demonstrations.

``MOMA_PAPER_EXPERTS`` names the folder; otherwise moma looks for ``shared/data/paper-experts``
beside (or above) the current folder and the source checkout. Users without the folder can still
do everything with experts and demonstrations moma makes itself.

Finding the folder trusts nothing in it: whatever lies at ``shared/data/paper-experts`` in any
parent folder could be anyone's. The release's files are pinned by their SHA-256
(``experts/paper_digests.json``); ``released_pin`` gives the ``trusted=`` value under which
``moma.data.load_demos`` unpickles that exact file and refuses any other.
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


def released_digests() -> dict[str, str]:
    """SHA-256 of each file of the paper's release, by its path under the release folder
    (``moma/experts/paper_digests.json``, computed once from the authors' files)."""
    import json

    pinned = Path(__file__).resolve().parent / "experts" / "paper_digests.json"
    try:
        return dict(json.loads(pinned.read_text(encoding="utf-8"))["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return {}  # an install without the list trusts no file by digest: --trusted still works


def released_pin(name: str) -> str | None:
    """``"sha256:<hex>"`` for the released file ``name`` (e.g. ``"AntBulletEnv-v0/demos.npz"``):
    the ``trusted=`` value that lets ``moma.data.load_demos`` unpickle that exact file and no
    other. None when ``name`` is not a released file."""
    digest = released_digests().get(name)
    return None if digest is None else f"sha256:{digest}"
