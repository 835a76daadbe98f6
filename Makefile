# Two commands do all the set-up on a fresh machine:
#   make demo   creates .venv when missing, installs moma, runs `moma demo`
#   make test   creates .venv when missing, installs moma with its test extras, runs the default suite
#   make docs   the same venv plus the docs extra and KaTeX (npm), then the site into site/ (--strict)
#   make docs-check   every page of site/ in headless Chromium (installed with apt-get when missing)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# torch first, pinned to the CPU build that lies on this machine's disk: an unpinned torch may pull
# a multi-GB CUDA build. The package itself accepts torch>=2.2,<3.
TORCH ?= torch==2.13.0

.PHONY: demo test test-slow docs docs-check venv clean

$(BIN)/moma: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(BIN)/moma

venv: $(BIN)/moma

demo: venv
	$(BIN)/moma demo

test: venv
	$(BIN)/python -m pytest -m "not slow" -q -rs

test-slow: venv
	$(BIN)/python -m pytest -m slow -q -rs

# The docs extra once per change of pyproject.toml (as $(BIN)/moma), so that a rebuild needs no
# network; the build itself fetches nothing (mkdocs.yml). NO_MKDOCS_2_WARNING silences the theme's
# banner about its successor, which is news, not a problem with the build.
$(VENV)/.docs-installed: $(BIN)/moma
	$(BIN)/python -m pip install -q -e ".[docs]"
	touch $@

# KaTeX (copied into the site by docs/hooks.py) and playwright-core (which drives the system's
# Chromium and downloads no browser), at the versions docs/tools/package-lock.json pins.
DOCS_TOOLS := docs/tools
$(DOCS_TOOLS)/node_modules/.installed: $(DOCS_TOOLS)/package.json $(DOCS_TOOLS)/package-lock.json
	@command -v npm >/dev/null || { echo "make docs needs Node.js 20 or later with npm (KaTeX and the browser check come from npm)"; exit 1; }
	npm ci --prefix $(DOCS_TOOLS) --no-audit --no-fund --loglevel=error
	touch $@

docs: $(VENV)/.docs-installed $(DOCS_TOOLS)/node_modules/.installed
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -d site

# The built site/ as a reader sees it: served on 127.0.0.1, every page loaded in headless Chromium;
# fails on a visible ```, raw TeX, a KaTeX error, a broken image, a console error or a request off
# the machine, and leaves full-page screenshots in site-check/. Run `make docs` first.
CHROMIUM ?= /usr/bin/chromium
docs-check: $(DOCS_TOOLS)/node_modules/.installed
	test -x $(CHROMIUM) || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium; }
	CHROMIUM=$(CHROMIUM) node $(DOCS_TOOLS)/check.mjs site site-check

clean:
	rm -rf $(VENV) build site site-check $(DOCS_TOOLS)/node_modules *.egg-info src/*.egg-info
