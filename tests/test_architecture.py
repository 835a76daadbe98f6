"""The package's layers: nothing below imports what stands above it, and no module imports itself
back through others (every import counts, at module level or inside a function)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "moma"

#: packages that must never import the experiment runner, the CLI or the demo (they stand above)
LOWER = ("moma.algorithms", "moma.game", "moma.data", "moma.training", "moma.tabular", "moma.envs", "moma.experts")
UPPER = ("moma.experiments", "moma.cli", "moma.demo")


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in SRC.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                if t in modules and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def test_lower_layers_never_import_the_upper_ones():
    bad = sorted((m, d) for m, deps in import_graph().items() for d in deps
                 if m.startswith(LOWER) and d.startswith(UPPER))
    assert not bad, bad


#: (importer, imported): a package of moma that must not import another, though both are LOWER
WRONG_WAY = [("moma.data", "moma.experts")]  # the experts collect data; data knows nothing of them


def test_no_wrong_way_imports_between_lower_layers():
    graph = import_graph()
    bad = sorted((m, d) for m, deps in graph.items() for d in deps for low, high in WRONG_WAY
                 if (m == low or m.startswith(low + ".")) and (d == high or d.startswith(high + ".")))
    assert not bad, bad


def test_the_wrong_way_check_sees_an_import_inside_a_function(tmp_path, monkeypatch):
    pkg = tmp_path / "moma"
    (pkg / "data").mkdir(parents=True)
    (pkg / "experts").mkdir()
    for path in (pkg / "__init__.py", pkg / "data" / "__init__.py", pkg / "experts" / "__init__.py"):
        path.write_text("")
    (pkg / "data" / "cli.py").write_text("def f():\n    from moma.experts import load_expert\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", pkg)
    graph = import_graph()
    assert "moma.experts" in graph["moma.data.cli"]


def test_no_import_cycles():
    graph = import_graph()
    # a package's __init__ re-exporting its own modules is not a cycle of the code
    edges = {m: {d for d in deps if not (m + ".").startswith(d + ".")} for m, deps in graph.items()}
    color: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        color[node] = 1
        stack.append(node)
        for nxt in sorted(edges[node]):
            if color.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in color:
                visit(nxt, stack)
        stack.pop()
        color[node] = 2

    for node in sorted(edges):
        if node not in color:
            visit(node, [])
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)
