"""``moma envs``: list the environments moma knows."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("envs", help="list the environments moma knows", description="List moma's environments.")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from rich.table import Table

    from moma.console import console
    from moma.envs import ENVS
    from moma.envs.registry import paper_expert_path

    table = Table(title="moma environments")
    table.add_column("id", no_wrap=True)
    table.add_column("description")
    for col in ("expert J", "preset", "paper expert"):
        table.add_column(col, no_wrap=True)
    for info in ENVS.values():
        path = paper_expert_path(info.env_id)
        table.add_row(
            info.env_id + (" *" if info.in_paper else ""),
            info.description,
            "" if info.expert_return is None else f"{info.expert_return:g}",
            info.preset or ("scripted" if info.env_id == "moma/Forest-v0" else ""),
            "yes" if path is not None and path.exists() else "no",
        )
    console.print(table)
    console.print("* used in the paper's experiments. Any other Gymnasium id works with make_env too.")
    return 0
