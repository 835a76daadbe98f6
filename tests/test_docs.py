"""The documentation's code runs: every ```python block of README.md and docs/**/*.md.

Each page's blocks run in order in one namespace (a later block may use an earlier block's names),
inside a fresh temporary working directory of the page's own, with ``MPLBACKEND=Agg``, moma's
cache and Minari's dataset folder inside it, and one torch thread. One test per block, so a
failure names the page and the block number (and the block's line), and running one block alone
first runs those before it.

Classes in the fence's attribute list say what a block needs, written as ```` ```python {.api} ````
(pymdownx.superfences reads the braces as HTML attributes, so the block still renders as code; a
bare word after ``python`` would not, and the test below refuses one):

- ``{.api}``: the learner API (``moma.BC``, ``moma.train``, ...); skipped, saying so, while
  ``moma`` has no ``BC``. Such blocks sit only in "Usage" sections and in getting-started's first
  training run (checked below), and no other block uses their names.
- ``{.paper}``: the paper's released data (``../shared/data/paper-experts``, relative to the
  repository root); skipped where it is absent. A block that names ``paper-experts`` counts as
  one too (the README cannot carry the word). The working directory is laid out so that the
  relative path resolves: ``<tmp>/work`` with ``<tmp>/shared/data/paper-experts`` beside it.

Other fenced blocks (bash, text, ...) are not run. The examples use tiny budgets.

Below them: the built site (from a text-only build into a temporary folder) and the README are
grepped for what a user's manual must not say (issue numbers, closing notes, machine nicknames,
local paths); the browser check of ``make docs-check`` (docs/tools/check.mjs) is run on a page
with each failure class and on a clean one, where node, its npm packages and Chromium are there;
and KaTeX is checked to be served from the site.
"""

from __future__ import annotations

import dataclasses
import html
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import traceback
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

_OPEN = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*)$")
# an info string superfences renders: a language, then optionally one {attribute list}
_INFO = re.compile(r"^(?P<lang>[\w+-]*)\s*(?:\{(?P<attrs>[^{}]*)\})?\s*$")


def fence_info(info: str, where: str) -> tuple[str, frozenset[str]]:
    """The language and the classes of a fence's info string (``python {.api}`` -> python, {api}).

    Anything else after the language (``python api``) makes superfences render the whole block as
    a paragraph, so it is an error, naming ``where``."""
    m = _INFO.match(info.strip())
    if m is None:
        raise ValueError(f"{where}: fence info {info.strip()!r} does not render as code; write ```python {{.tag}}")
    attrs = (m.group("attrs") or "").split()
    return m.group("lang"), frozenset(a[1:] for a in attrs if a.startswith("."))


@dataclasses.dataclass(frozen=True)
class Block:
    page: str  # path relative to the repository root
    number: int  # 1-based among the page's python blocks
    line: int  # line of the opening fence
    code: str
    tags: frozenset[str]
    heading: str  # the nearest heading above the block

    @property
    def needs_api(self) -> bool:
        return "api" in self.tags

    @property
    def needs_paper(self) -> bool:
        return "paper" in self.tags or "paper-experts" in self.code


def extract_blocks(text: str, page: str) -> list[Block]:
    """The ```python blocks of a markdown text, with their fence classes and headings."""
    blocks: list[Block] = []
    lines = text.splitlines()
    heading = ""
    i = 0
    while i < len(lines):
        line = lines[i]
        m = _OPEN.match(line)
        if not m:
            if line.startswith("#"):
                heading = line.lstrip("#").strip()
            i += 1
            continue
        fence, indent = m.group("fence"), m.group("indent")
        lang, tags = fence_info(m.group("info"), f"{page}, line {i + 1}")
        body: list[str] = []
        j = i + 1
        close = re.compile(rf"^[ \t]*{re.escape(fence[0])}{{{len(fence)},}}\s*$")
        while j < len(lines) and not close.match(lines[j]):
            body.append(lines[j][len(indent):] if lines[j].startswith(indent) else lines[j].lstrip())
            j += 1
        if lang == "python":
            blocks.append(Block(page, len(blocks) + 1, i + 1, "\n".join(body) + "\n", tags, heading))
        i = j + 1
    return blocks


def pages() -> list[Path]:
    """README.md and the site's pages (not docs/tools/, the build's npm packages and their READMEs)."""
    return [ROOT / "README.md", *sorted(p for p in DOCS.rglob("*.md") if "tools" not in p.relative_to(DOCS).parts)]


def all_blocks() -> list[Block]:
    out = []
    for path in pages():
        out.extend(extract_blocks(path.read_text(encoding="utf-8"), path.relative_to(ROOT).as_posix()))
    return out


def api_available() -> bool:
    import moma

    return hasattr(moma, "BC")


def paper_data() -> Path | None:
    from moma.paths import paper_experts_dir

    return paper_experts_dir()


class PageRun:
    """One page's namespace and working directory; blocks run in order, each at most once."""

    def __init__(self, page: str, base: Path):
        self.page = page
        self.base = base
        self.work = base / "work"
        self.work.mkdir(parents=True)
        paper = paper_data()
        if paper is not None:
            (base / "shared" / "data").mkdir(parents=True)
            (base / "shared" / "data" / "paper-experts").symlink_to(paper, target_is_directory=True)
        self.namespace: dict = {"__name__": "__docs__"}
        self.outcomes: dict[int, str | None] = {}  # block number -> None (ran), or why it did not

    def why_skip(self, block: Block) -> str | None:
        if block.needs_api and not api_available():
            return "library API not yet available"
        if block.needs_paper and paper_data() is None:
            return "the paper's data (../shared/data/paper-experts) is not on this machine"
        return None

    def run(self, block: Block, earlier: list[Block], monkeypatch) -> None:
        import torch

        # One torch thread, as `moma demo` does: the examples' tiny networks run fastest on one,
        # and two spin against each other on a busy machine (PPO on CartPole 13x slower here).
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            self._run(block, earlier, monkeypatch)
        finally:
            torch.set_num_threads(threads)

    def _run(self, block: Block, earlier: list[Block], monkeypatch) -> None:
        monkeypatch.chdir(self.work)
        monkeypatch.setenv("MPLBACKEND", "Agg")
        monkeypatch.setenv("MOMA_CACHE", str(self.base / "cache"))
        monkeypatch.setenv("MINARI_DATASETS_PATH", str(self.base / "minari"))
        for b in earlier:  # blocks before this one that have not run yet (this block run alone)
            if b.number not in self.outcomes:
                self._execute(b, fail=False)
        failed = [n for n, why in self.outcomes.items() if why and why.startswith("failed")]
        if failed:
            pytest.skip(f"block {failed[0]} of {self.page} failed before this one")
        why = self.why_skip(block)
        if why:
            self.outcomes[block.number] = why
            pytest.skip(why)
        self._execute(block, fail=True)

    def _execute(self, block: Block, fail: bool) -> None:
        why = self.why_skip(block)
        if why:
            self.outcomes[block.number] = why
            return
        try:
            exec(compile(block.code, f"{block.page}, block {block.number}", "exec"), self.namespace)
        except BaseException as err:  # noqa: BLE001 (any failure is the block's, SystemExit included)
            self.outcomes[block.number] = "failed"
            if not fail:
                return
            tb = "".join(traceback.format_exception(err))
            pytest.fail(f"{block.page}, block {block.number} (line {block.line}, under '{block.heading}') "
                        f"raised {type(err).__name__}: {err}\n\n{block.code}\n{tb}", pytrace=False)
        self.outcomes[block.number] = None


BLOCKS = all_blocks()
_RUNS: dict[str, PageRun] = {}


@pytest.mark.parametrize("block", [pytest.param(b, id=f"{b.page}-{b.number}") for b in BLOCKS])
def test_block_runs(block: Block, tmp_path_factory, monkeypatch):
    if block.page not in _RUNS:
        _RUNS[block.page] = PageRun(block.page, tmp_path_factory.mktemp(re.sub(r"\W", "_", block.page)))
    earlier = [b for b in BLOCKS if b.page == block.page and b.number < block.number]
    _RUNS[block.page].run(block, earlier, monkeypatch)


# -- the rules the blocks follow ---------------------------------------------------------------


def test_blocks_are_found():
    """The parser sees the pages' blocks (a regression here would make the test above vacuous)."""
    by_page = {b.page for b in BLOCKS}
    for page in ("docs/tabular.md", "docs/concepts.md", "docs/experiments.md", "docs/getting-started.md", "docs/index.md", "docs/coming-from.md"):
        assert page in by_page, f"{page} has no python block"
    assert not [p for p in by_page if "node_modules" in p]


def test_extract_blocks_reads_fence_classes_and_headings():
    text = "# A\n```python\nx = 1\n```\n## Usage\n````python {.api}\ny = 2\n```\nstill y\n````\n```bash\nls\n```\n  ```python { .paper }\n  z = 3\n  ```\n"
    blocks = extract_blocks(text, "p.md")
    assert [(b.number, b.heading, sorted(b.tags)) for b in blocks] == [(1, "A", []), (2, "Usage", ["api"]), (3, "Usage", ["paper"])]
    assert blocks[1].code == "y = 2\n```\nstill y\n"
    assert blocks[2].code == "z = 3\n" and blocks[2].needs_paper


def test_fence_words_that_break_rendering_are_refused():
    """A bare word after the language (the old ```python api) renders the block as a paragraph."""
    with pytest.raises(ValueError, match=r"p.md, line 2: fence info 'python api' does not render"):
        extract_blocks("x\n```python api\ny = 1\n```\n", "p.md")
    assert fence_info("python {.api .paper}", "p") == ("python", frozenset({"api", "paper"}))
    assert fence_info("bash", "p") == ("bash", frozenset())


def test_api_blocks_only_in_usage_sections():
    """``{.api}`` blocks live in "Usage" sections (and getting-started's first training run),
    so that every other block runs today."""
    for b in BLOCKS:
        if b.needs_api:
            assert "usage" in b.heading.lower() or (b.page == "docs/getting-started.md" and "first training run" in b.heading.lower()), (
                f"{b.page}, block {b.number} (line {b.line}) is a python {{.api}} block under '{b.heading}'"
            )


def test_every_algorithm_page_has_usage_and_config_table():
    names = ("bc", "valuedice", "advil", "gail", "sqil", "adril", "dagger", "daequil")
    for name in names:
        text = (DOCS / "algorithms" / f"{name}.md").read_text(encoding="utf-8")
        assert re.search(r"^## Usage", text, re.M), f"algorithms/{name}.md has no Usage section"
        assert f"<!-- config-table: moma.algorithms.{name}.Config -->" in text, f"algorithms/{name}.md has no Config table"
        assert any(b.needs_api for b in extract_blocks(text, name)), f"algorithms/{name}.md has no python api example"


def _hooks():
    spec = importlib.util.spec_from_file_location("moma_docs_hooks", DOCS / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_config_tables_list_every_field():
    hooks = _hooks()
    for name in ("bc", "valuedice", "advil", "gail", "sqil", "adril", "dagger", "daequil"):
        path = f"moma.algorithms.{name}.Config"
        table = hooks.config_table(path)
        cls = hooks.resolve(path)
        for f in dataclasses.fields(cls):
            row = next((r for r in table.splitlines() if r.startswith(f"| `{f.name}` |")), None)
            assert row is not None, f"{path}: no row for {f.name}"
            assert not row.endswith("|  |"), f"{path}.{f.name}: no help text (metadata or comment)"


def test_config_table_marker_errors():
    hooks = _hooks()
    with pytest.raises(TypeError, match="not a dataclass"):
        hooks.config_table("moma.tabular.payoffs.payoff")
    with pytest.raises(ModuleNotFoundError):
        hooks.config_table("moma.nonexistent.Config")
    assert os.path.basename(hooks.__file__) == "hooks.py"


# -- the site speaks to users, not of the project's history -------------------------------------

#: What a user's manual must not say: issue numbers, closing notes, the nicknames of the machines
#: the project ran on, local paths, and lab-note sections.
HISTORY = (
    r"\bissues? #?\d+",
    r"closing notes?",
    r"\bthe (?:Intel|AMD)\b[\w\s-]{0,20}? machine",
    r"\b(?:this|the) \d-core machine",
    r"this project's",
    r"(?-i:\bNOTES\b)",
    r"/work/",
    r"/root/",
    r"/home/",
    r"Fixed-seed numbers for refactors",
    r"before the estimates were measured",
)
_HISTORY = re.compile("|".join(f"(?:{p})" for p in HISTORY), re.I)


def history_in(text: str, where: str) -> list[str]:
    """Every HISTORY match in a text, as 'where: ...context...'."""
    return [f"{where}: ...{text[max(0, m.start() - 40):m.end() + 40]}..." for m in _HISTORY.finditer(text)]


def site_text(site: Path) -> dict[str, str]:
    """The text of every page of a built site (tags stripped) and of its search index."""
    out = {}
    for path in sorted(site.rglob("*.html")):
        raw = re.sub(r"<script\b.*?</script>|<style\b.*?</style>", " ", path.read_text(encoding="utf-8"), flags=re.S)
        out[path.relative_to(site).as_posix()] = re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", " ", raw)))
    index = site / "search" / "search_index.json"
    if index.is_file():
        out["search/search_index.json"] = html.unescape(index.read_text(encoding="utf-8"))
    return out


@pytest.fixture(scope="module")
def built_site(tmp_path_factory) -> Path:
    """The site built from this checkout into a temporary folder (text only: no KaTeX needed), or
    the folder MOMA_DOCS_SITE names (to check a site built elsewhere)."""
    if os.environ.get("MOMA_DOCS_SITE"):
        return Path(os.environ["MOMA_DOCS_SITE"])
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    site = tmp_path_factory.mktemp("site")
    env = {**os.environ, "MOMA_DOCS_WITHOUT_KATEX": "1", "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return site


def test_history_patterns_match_what_they_are_for():
    for said in ("as issue 18 reads them", "issue #18 tracks them", "the issues' closing notes have the runs",
                 "on the Intel machine", "on the Intel Xeon machine (AVX-512)", "the AMD EPYC machine of seeds 0-3",
                 "on this project's 2-core machine", "one core of the 2-core machine", "in the authors' runs (NOTES)",
                 "the NOTES.md payoffs", "--imitation-python /work/venvs/imitation/bin/python", "into /root/.cache",
                 "## Fixed-seed numbers for refactors", "2 h 30 min before the estimates were measured"):
        assert len(history_in(said, "x")) == 1, said
    for fine in ("on a 2-core AMD EPYC", "on an Intel Xeon (AVX-512, AMX)", "B.3 notes that", "issues are welcome",
                 "on this machine", "a loaded 2-core machine", "the paper's Table 1"):
        assert history_in(fine, "x") == [], fine


def test_site_and_readme_do_not_speak_of_the_projects_history(built_site):
    """No page of the built site (the API pages from the docstrings included), nor the README,
    names an issue, a closing note, a machine's nickname or a local path."""
    texts = site_text(built_site)
    assert "index.html" in texts and "api/tabular/index.html" in texts, sorted(texts)[:5]
    hits = [h for where, text in texts.items() for h in history_in(text, where)]
    hits += history_in((ROOT / "README.md").read_text(encoding="utf-8"), "README.md")
    assert not hits, f"{len(hits)} passages speak of the project's history:\n" + "\n".join(hits[:40])


# -- the browser check (docs/tools/check.mjs, `make docs-check`) catches each failure class -----

CHECK = DOCS / "tools" / "check.mjs"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")

_BROKEN_PAGE = """<!doctype html><html><head><meta charset="utf-8"></head><body><article>
<p>```python api from moma import BC</p>
<p>\\[ \\sup_f U(\\pi, f) \\]</p>
<div class="arithmatex">E = m</div>
<span class="katex-error" title="ParseError: KaTeX parse error">\\frac{</span>
<img src="missing.png" alt="a figure">
<img src="http://example.invalid/remote.png" alt="from elsewhere">
<script>console.error("boom")</script>
<pre><code>print("a code block may show \\( and $$")</code></pre>
</article></body></html>"""
_CLEAN_PAGE = """<!doctype html><html><head><meta charset="utf-8"></head><body><article>
<p>Nothing wrong here.</p><pre><code>x = "\\("</code></pre></article></body></html>"""


def _run_check(site: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    if not (shutil.which("node") and (DOCS / "tools" / "node_modules" / "playwright-core").is_dir() and os.access(CHROMIUM, os.X_OK)):
        pytest.skip("the browser check needs node, `npm ci --prefix docs/tools` and Chromium (make docs-check installs them)")
    return subprocess.run(["node", str(CHECK), str(site), str(tmp_path / "shots")], capture_output=True, text=True, timeout=180)


def test_browser_check_reports_every_failure_class(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text(_BROKEN_PAGE, encoding="utf-8")
    done = _run_check(site, tmp_path)
    assert done.returncode == 1, done.stdout + done.stderr
    summary = next(line for line in done.stdout.splitlines() if line.startswith("docs-check: 1 pages,"))
    for name, count in (("backticks", 1), ("raw-maths", 2), ("maths-error", 1), ("broken-image", 2), ("external", 1)):
        assert f"{name} {count} on 1 pages" in summary, summary
    assert "console-error 0 " not in summary, summary  # the script's error and the failed loads
    assert (tmp_path / "shots" / "home.png").is_file()


def test_browser_check_passes_a_clean_page(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text(_CLEAN_PAGE, encoding="utf-8")
    done = _run_check(site, tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "docs-check: passed" in done.stdout


def test_katex_is_served_from_the_site(tmp_path, monkeypatch):
    """The hook copies KaTeX's script, stylesheet, fonts and licence under assets/katex/, and fails
    the build, saying how to install it, when the npm package is missing."""
    hooks = _hooks()
    monkeypatch.setattr(hooks, "KATEX", tmp_path / "katex")
    with pytest.raises(FileNotFoundError, match=r"KaTeX is not installed; run `make docs`"):
        hooks.katex_files(str(tmp_path / "site"))
    dist = tmp_path / "katex" / "dist"
    (dist / "contrib").mkdir(parents=True)
    (dist / "fonts").mkdir()
    for name in ("katex.min.js", "katex.min.css", "contrib/auto-render.min.js", "fonts/KaTeX_Main-Regular.woff2",
                 "fonts/KaTeX_Main-Regular.ttf"):
        (dist / name).write_text("x")
    (tmp_path / "katex" / "LICENSE").write_text("MIT")
    served = sorted(f.dest_uri for f in hooks.katex_files(str(tmp_path / "site")))
    assert served == ["assets/katex/LICENSE", "assets/katex/contrib/auto-render.min.js", "assets/katex/fonts/KaTeX_Main-Regular.woff2",
                      "assets/katex/katex.min.css", "assets/katex/katex.min.js"]
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for uri in ("assets/katex/katex.min.js", "assets/katex/contrib/auto-render.min.js", "assets/katex/katex.min.css"):
        assert f"  - {uri}\n" in config, uri
    assets = config.split("extra_css:")[1].split("markdown_extensions:")[0]
    assert "http" not in assets and "//" not in assets, assets


def test_config_table_types_with_a_union_render_without_a_backslash():
    r"""`int | None` in a table cell: a backtick span would show the escape (`int \| None`)."""
    row = next(r for r in _hooks().config_table("moma.algorithms.adril.Config").splitlines() if r.startswith("| `restart_every` |"))
    assert "| <code>int &#124; None</code> | <code>1250</code> |" in row, row
    assert "\\" not in row.split(" | ")[1]
