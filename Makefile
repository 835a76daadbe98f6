# Two commands do all the set-up on a fresh machine:
#   make demo   creates .venv when missing, installs moma, runs `moma demo`
#   make test   creates .venv when missing, installs moma with its test extras, runs the default suite
#   make docs   the same venv plus the docs extra, then the documentation site into site/ (--strict)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# torch first, pinned to the CPU build that lies on this machine's disk: an unpinned torch may pull
# a multi-GB CUDA build. The package itself accepts torch>=2.2,<3.
TORCH ?= torch==2.13.0

.PHONY: demo test test-slow docs venv clean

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

docs: $(VENV)/.docs-installed
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -d site

clean:
	rm -rf $(VENV) build site *.egg-info src/*.egg-info
