"""Experts: one interface for callables, SB3 models, the paper's zips, the forest demonstrator.

``load_expert(spec, env_id)`` accepts:

- ``"paper"``: the paper's released expert for ``env_id`` (from ../shared/data/paper-experts or
  ``MOMA_PAPER_EXPERTS``);
- ``"forest"``: the scripted forest demonstrator;
- a path to a moma policy zip, a 2021 paper zip (SB3 0.x) or a current SB3 zip, told apart by
  their contents;
- an expert folder written by ``train_expert`` (its ``expert.zip``).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from moma.errors import ConfigError, DataError
from moma.experts.base import CallableExpert, Expert
from moma.experts.collect import collect_demos
from moma.experts.paper import load_paper_expert, read_sb3_version
from moma.experts.sb3 import SB3Expert, load_sb3_expert


def load_expert(spec: str | Path, env_id: str | None = None) -> Expert:
    from moma.envs import env_info

    spec_str = str(spec)
    info = env_info(env_id) if env_id else None
    if spec_str == "forest":
        from moma.envs.forest import ForestDemonstrator

        return ForestDemonstrator()
    if spec_str == "paper":
        from moma.envs.registry import paper_expert_path

        if env_id is None:
            raise ConfigError("the 'paper' expert needs an environment (--env)")
        path = paper_expert_path(env_id)
        if path is None or not path.exists():
            raise ConfigError(
                f"no paper expert for {env_id!r}: the paper's experts are read from ../shared/data/paper-experts "
                "or the folder named by MOMA_PAPER_EXPERTS; train one instead with `moma expert train`"
            )
        spec = path
    path = Path(spec)
    if path.is_dir():
        path = path / "expert.zip"
    if not path.exists():
        raise DataError(f"{path}: no such expert file (expected 'paper', 'forest', or a .zip)")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except zipfile.BadZipFile:
        raise DataError(f"{path}: not a zip file; expected a moma policy or an SB3 model") from None
    if "policy.json" in names:
        from moma.policies import load_policy

        return load_policy(path)
    version = read_sb3_version(path)
    if version is None or version.startswith("0."):
        # 2021 zips (SB3 0.x; some carry no version file): load on the full state when the env hides part of it from the learner
        reads_full = info is not None and info.expert_obs is not None
        return load_paper_expert(path, env_id=None if reads_full else env_id)
    return load_sb3_expert(path, env_id)


__all__ = [
    "CallableExpert",
    "Expert",
    "SB3Expert",
    "collect_demos",
    "load_expert",
    "load_paper_expert",
    "load_sb3_expert",
]
