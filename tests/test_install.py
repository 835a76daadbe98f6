"""What a fresh machine needs: every module imports, every import is declared, the demo runs.

These run in the virtual environment that the README's commands create (``make test``), so a
dependency installed by hand elsewhere cannot hide a missing declaration (tqdm was one: SB3's
progress bar imports it only when a bar is drawn).
"""

from __future__ import annotations

import ast
import importlib
import os
import pkgutil
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

import moma

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "moma"

#: Imported only by a dependency at run time, so no ``import`` in moma names them.
RUNTIME_ONLY = {"tqdm": "stable_baselines3's progress bar (moma demo, moma expert train)"}


def all_modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages(moma.__path__, "moma."))


def test_every_module_imports():
    failed = {}
    for name in all_modules():
        try:
            importlib.import_module(name)
        except Exception as err:  # noqa: BLE001 - report every failure at once
            failed[name] = f"{type(err).__name__}: {err}"
    assert not failed, failed


def _declared() -> set[str]:
    """Distribution names in pyproject's dependencies and extras, normalised."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    specs = list(project["dependencies"]) + [s for extra in project.get("optional-dependencies", {}).values() for s in extra]
    names = set()
    for spec in specs:
        name = spec.split(";")[0].split("[")[0]
        for sep in "<>=!~ ":
            name = name.split(sep)[0]
        names.add(name.strip().lower().replace("_", "-"))
    return names


def _optional() -> set[str]:
    """Distributions that only an optional extra outside ``test`` declares (not installed by ``make test``)."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"].get("optional-dependencies", {})
    tested = {s.split("[")[0].split(">")[0].split("=")[0].strip() for s in extras.get("test", [])}
    return {s.split("[")[0].split(">")[0].split("=")[0].strip() for name, specs in extras.items() if name != "test"
            for s in specs} - tested


def _imported_top_levels() -> dict[str, str]:
    """Top-level modules that src/moma imports anywhere (module level or inside functions)."""
    found: dict[str, str] = {}
    for path in SRC.rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], str(path.relative_to(ROOT)))
    return found


def test_every_third_party_import_is_declared():
    declared = _declared()
    providers = metadata.packages_distributions()
    missing = {}
    for top, where in sorted({**_imported_top_levels(), **{k: v for k, v in RUNTIME_ONLY.items()}}.items()):
        if top == "moma" or top in sys.stdlib_module_names:
            continue
        dists = {d.lower().replace("_", "-") for d in providers.get(top, [])}
        if not dists and top in _optional():  # an optional extra's (wandb), absent from this environment
            continue
        if not dists:
            missing[top] = f"{where}: not installed in this environment"
        elif not dists & declared:
            missing[top] = f"{where}: provided by {sorted(dists)}, none of which pyproject.toml declares"
    assert not missing, missing


def test_the_demo_runs_with_progress_bars(tmp_path):
    """``moma demo`` end to end, as the README's first command runs it, on a small expert budget.

    A fresh expert is trained (SB3's progress bar on), every section runs, and the report is written."""
    out, expert_dir = tmp_path / "demo", tmp_path / "expert"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-m", "moma.cli", "demo", "--out", str(out), "--expert-dir", str(expert_dir), "--expert-steps", "2048"],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "demo finished" in proc.stdout
    report = (out / "report.md").read_text()
    for heading in ("## 1. Expert", "## 2. Demonstrations", "## 3. Evaluation"):
        assert heading in report
    assert "not available yet" not in report, report
    assert (expert_dir / "expert.json").exists() and (out / "evaluation.png").stat().st_size > 0


@pytest.mark.parametrize("argv", [["--expert-steps", "0"], ["--sections", "nope"]])
def test_the_demo_refuses_bad_options(argv, tmp_path, capsys):
    from moma.cli import main

    assert main(["demo", "--out", str(tmp_path), *argv]) == 1
    assert "error" in capsys.readouterr().err
