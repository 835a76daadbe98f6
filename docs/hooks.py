"""MkDocs hooks: tables of a Config dataclass's fields, read from the code at build time, the
results page's tables and figure made from the run records in ``results/``, and KaTeX served from
the site itself.

A page writes ``<!-- config-table: moma.algorithms.bc.Config -->`` and gets a markdown table of
every field of that dataclass: name, type, default and help. The help is the field's
``metadata["help"]`` (the offline and interactive learners, whose help is also the CLI's), else the
comment on the field's line or on the lines just above it (the online learners write their
Tables 8 to 10 there). Inherited fields are included, so SQIL's and AdRIL's tables show the SAC
settings of ``OffPolicyConfig`` too. A dotted path that does not import, or that is not a
dataclass, fails the build.

The results page writes ``<!-- results-table -->`` and ``<!-- results-figure -->``: they become
the table of every result in the results tree (``moma.results_page.results_table``: per seed,
mean ± s.e., the IQM with its rliable interval, the paper's value) and an image of the learning
curves against the paper's (``moma.results_page.curves_png``), drawn at build time and served as
``img/results-curves.png``. The tree is the repository's ``results/`` (``MOMA_RESULTS_DIR``
names another, for a test), so the page cannot disagree with the records.

KaTeX (its script, stylesheet, fonts, auto-render extension and licence) is copied into the site
under ``assets/katex/`` from the npm package that ``make docs`` installs into ``docs/tools``
(``npm ci``), so that the maths renders with no network at view time. Without it the build fails,
saying how to install it (``MOMA_DOCS_WITHOUT_KATEX=1`` builds without it, for a test that reads
only the pages' text).
"""

from __future__ import annotations

import dataclasses
import html
import importlib
import importlib.util
import inspect
import os
import re
import tokenize
import typing
from io import StringIO
from pathlib import Path

from mkdocs.structure.files import File

MARKER = re.compile(r"<!--\s*config-table:\s*([\w.]+)\s*-->")
RESULTS_TABLE = re.compile(r"<!--\s*results-table\s*-->")
RESULTS_FIGURE = re.compile(r"<!--\s*results-figure\s*-->")
RESULTS_PNG = "img/results-curves.png"
ROOT = Path(__file__).resolve().parent.parent
_FIELD_LINE = re.compile(r"^\s*(\w+)\s*:")
KATEX = Path(__file__).resolve().parent / "tools" / "node_modules" / "katex"
# what the pages load (mkdocs.yml's extra_css and extra_javascript), the fonts katex.min.css names,
# and the licence that must travel with them
KATEX_FILES = ("dist/katex.min.js", "dist/katex.min.css", "dist/contrib/auto-render.min.js", "LICENSE")


def resolve(path: str):
    """The object at a dotted path ``package.module.Name``."""
    module_name, _, attr = path.rpartition(".")
    return getattr(importlib.import_module(module_name), attr)


def _comments(cls) -> dict[str, str]:
    """Field name -> the comment of its line (or of the comment lines just above it), over the MRO."""
    found: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = inspect.getsource(klass)
        except (OSError, TypeError):
            continue
        lines = source.splitlines()
        trailing: dict[int, str] = {}
        for tok in tokenize.generate_tokens(StringIO(source).readline):
            if tok.type == tokenize.COMMENT:
                trailing[tok.start[0]] = tok.string.lstrip("#").strip()
        above: list[str] = []
        for number, line in enumerate(lines, start=1):
            stripped = line.strip()
            if stripped.startswith("#"):
                above.append(trailing.get(number, ""))
                continue
            match = _FIELD_LINE.match(line)
            if match and not stripped.startswith(("def ", "class ", "@")):
                own = trailing.get(number)
                text = own if own else " ".join(above)
                if text:
                    found[match.group(1)] = text
            above = []
    return found


def _type_name(hint) -> str:
    text = hint.__name__ if isinstance(hint, type) else str(hint)
    return text.replace("typing.", "")


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _code_cell(text: str) -> str:
    """Code in a table cell: an HTML code element whose | is an entity, so that neither the table
    splits there nor a backslash shows (a backtick span in a table cell keeps the escape's \\)."""
    return "<code>" + html.escape(str(text).replace("\n", " ")).replace("|", "&#124;") + "</code>"


def config_table(path: str) -> str:
    """The markdown table of the dataclass at ``path``."""
    cls = resolve(path)
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"config-table: {path} is not a dataclass")
    hints = typing.get_type_hints(cls)
    comments = _comments(cls)
    rows = ["| field | type | default | what it is (and where the paper says so) |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = repr(f.default)
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = repr(f.default_factory())  # type: ignore[misc]
        else:
            default = "(required)"
        help_text = f.metadata.get("help") or comments.get(f.name, "")
        rows.append(f"| `{f.name}` | {_code_cell(_type_name(hints.get(f.name, f.type)))} | {_code_cell(default)} | {_cell(help_text)} |")
    return "\n".join(rows)


def results_dir() -> Path:
    """The results tree the page is made from: ``MOMA_RESULTS_DIR``, else the repository's ``results/``."""
    return Path(os.environ.get("MOMA_RESULTS_DIR") or ROOT / "results")


_RESULTS: dict[str, tuple[str, bytes]] = {}


def results_parts() -> tuple[str, bytes]:
    """The results table (markdown) and curves (PNG) of ``results_dir()``, made once per build."""
    key = str(results_dir())
    if key not in _RESULTS:
        from moma.results_page import page_parts

        if importlib.util.find_spec("rliable") is None:
            raise ModuleNotFoundError("the results page's intervals need rliable: run `make docs` "
                                      "(or pip install -e \".[docs]\")")

        _RESULTS.clear()
        _RESULTS[key] = page_parts(results_dir())
    return _RESULTS[key]


def on_pre_build(config):  # MkDocs hook signature: a rebuild (mkdocs serve) reads the records again
    _RESULTS.clear()


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 (MkDocs hook signature)
    markdown = MARKER.sub(lambda m: config_table(m.group(1)), markdown)
    if RESULTS_TABLE.search(markdown) or RESULTS_FIGURE.search(markdown):
        table, _ = results_parts()
        depth = page.file.src_uri.count("/")
        image = "../" * depth + RESULTS_PNG
        markdown = RESULTS_TABLE.sub(lambda m: table, markdown)
        markdown = RESULTS_FIGURE.sub(
            lambda m: f"![learning curves over seeds, from the run records, against the paper's]({image})", markdown)
    return markdown


def katex_files(site_dir: str) -> list[File]:
    """The KaTeX files the site serves, as MkDocs files under ``assets/katex/``."""
    if not (KATEX / "dist" / "katex.min.js").is_file():
        raise FileNotFoundError(f"{KATEX}: KaTeX is not installed; run `make docs` (or `npm ci --prefix docs/tools`)")
    wanted = [*KATEX_FILES, *(f"dist/fonts/{p.name}" for p in sorted((KATEX / "dist" / "fonts").iterdir()) if p.suffix in (".woff2", ".woff"))]
    out = []
    for rel in wanted:
        dest = "assets/katex/" + rel.removeprefix("dist/")
        out.append(File(rel, src_dir=str(KATEX), dest_dir=site_dir, use_directory_urls=False, dest_uri=dest))
    return out


def on_files(files, config):  # MkDocs hook signature
    _, png = results_parts()
    files.append(File.generated(config, RESULTS_PNG, content=png))
    if os.environ.get("MOMA_DOCS_WITHOUT_KATEX") == "1":  # a text-only build (tests/test_docs.py)
        return files
    for f in katex_files(config["site_dir"]):
        files.append(f)
    return files
