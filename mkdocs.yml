# moma's documentation site: `make docs` builds it into site/ with --strict (any warning fails).
# It builds offline: no plugin fetches anything at build time (no social cards, no privacy
# plugin downloads, no inventories), and the theme's web fonts are turned off.
site_name: moma
site_description: "Game-theoretic imitation learning: the algorithms of 'Of Moments and Matching' (Swamy et al., ICML 2021), their baselines, and an exact tabular toolkit."
repo_name: moma
strict: true
docs_dir: docs

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

# docs/hooks.py serves KaTeX (see below) and expands `<!-- config-table: moma.algorithms.bc.Config -->` into a table of every
# field of that dataclass (name, type, default, help), read from the code at build time, and the
# results page's `<!-- results-table -->` and `<!-- results-figure -->` from the run records in results/.
hooks:
  - docs/hooks.py

# hooks.py is build code, not a page; tools/ holds the npm packages of the build and of the
# browser check (KaTeX is copied from there into assets/katex/ by hooks.py); img/bounds/ is the
# committed output of `moma bounds --out docs/img/bounds`, whose bounds.md is not a page
exclude_docs: |
  hooks.py
  tools/
  img/bounds/bounds.md

# maths: pymdownx.arithmatex (generic) leaves \( \) and \[ \] in .arithmatex elements, and KaTeX,
# served from the site itself, renders them (no CDN: the pages work offline)
extra_css:
  - assets/katex/katex.min.css
  - stylesheets/extra.css
extra_javascript:
  - assets/katex/katex.min.js
  - assets/katex/contrib/auto-render.min.js
  - javascripts/katex.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_object_full_path: false
            show_symbol_type_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
            separate_signature: true
            show_signature_annotations: false
            # moma's docstrings are written as prose with indented lists, not strict Google
            # sections everywhere: do not warn about what griffe cannot parse as a section
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight:
      pygments_lang_class: true   # language-bash etc. on each block (docs/stylesheets/extra.css)
  - pymdownx.inlinehilite
  - pymdownx.superfences

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Coming from imitation or SB3: coming-from.md
  - Training: training.md
  - Extending moma: extending.md
  - Concepts: concepts.md
  - Algorithms:
      - Behavioural cloning: algorithms/bc.md
      - ValueDICE: algorithms/valuedice.md
      - AdVIL: algorithms/advil.md
      - GAIL: algorithms/gail.md
      - SQIL: algorithms/sqil.md
      - AdRIL: algorithms/adril.md
      - DAgger: algorithms/dagger.md
      - DAeQuIL: algorithms/daequil.md
  - The tabular toolkit: tabular.md
  - Experiments: experiments.md
  - Formats and Minari: formats.md
  - Results: results.md
  - API reference:
      - Overview: api/index.md
      - moma.training: api/training.md
      - moma.data: api/data.md
      - moma.experts: api/experts.md
      - moma.evaluation: api/evaluation.md
      - moma.policies and moma.nets: api/policies.md
      - moma.envs: api/envs.md
      - moma.tabular: api/tabular.md
      - moma.game: api/game.md
      - moma.algorithms: api/algorithms.md
      - moma.experiments: api/experiments.md
