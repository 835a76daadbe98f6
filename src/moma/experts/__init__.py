"""Experts: one interface for callables, SB3 models, the paper's zips, the forest demonstrator.

``load_expert(spec, env_id)`` accepts:

- ``"paper"``: the paper's released expert for ``env_id`` (from ../shared/data/paper-experts or
  ``MOMA_PAPER_EXPERTS``);
- ``"forest"``: the scripted forest demonstrator;
- a path to a moma policy zip, a 2021 paper zip (SB3 0.x) or a current SB3 zip, told apart by
  their contents;
- an expert folder written by ``train_expert`` (its ``expert.zip``).

None of these is unpickled: policies and the paper's zips are plain JSON and state dicts, and SB3
zips are rebuilt from their readable parts (``moma.experts.sb3``). An SB3 zip that cannot be
rebuilt so needs ``trusted=True`` (CLI ``--trusted``), which lets SB3's own loader unpickle it.
"""

from __future__ import annotations

from pathlib import Path

from moma.errors import ConfigError
from moma.experts.base import CallableExpert, Expert
from moma.experts.collect import collect_demos
from moma.experts.paper import load_paper_expert, read_sb3_version
from moma.experts.sb3 import SB3Expert, load_sb3_expert
from moma.files import open_regular, open_zip


def load_expert(spec: str | Path, env_id=None, trusted: bool = False, device="cpu") -> Expert:
    """The expert ``spec`` names (see the module docstring); ``trusted`` only matters for SB3 zips
    that moma cannot rebuild without unpickling. ``device`` (``"auto"``, ``"cpu"``, ``"cuda"``):
    where an SB3 expert acts; moma policies and the paper's zips act on the CPU."""
    from moma.nets import resolve_device

    device = resolve_device(device, "expert loading")
    if env_id is not None:
        from moma.envs import as_env_source

        env_id = as_env_source(env_id)  # an id, an instance or a factory: its spaces and its id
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
    with open_regular(path, kind="expert file", expected="'paper', 'forest', or a .zip") as handle:
        with open_zip(handle, path, "a zip file (a moma policy or an SB3 model)") as zf:
            names = set(zf.namelist())
    if "policy.json" in names:
        from moma.policies import load_policy

        return load_policy(path)
    # an expert of the full state, on an env that hides part of it from the learner, is checked
    # against the full state (it reads info["full_obs"]), not the learner's spaces
    reads_full = info is not None and info.expert_obs is not None
    version = read_sb3_version(path)
    if version is None or version.startswith("0."):
        # 2021 zips (SB3 0.x; some carry no version file)
        return load_paper_expert(path, env_id=None if reads_full else env_id)
    return load_sb3_expert(path, None if reads_full else env_id, trusted=trusted, device=device)


__all__ = [
    "CallableExpert",
    "Expert",
    "SB3Expert",
    "collect_demos",
    "load_expert",
    "load_paper_expert",
    "load_sb3_expert",
]
