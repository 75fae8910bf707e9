# The documentation site: the guides of docs/ and an API reference from the docstrings
# (mkdocstrings reads the source under src/ without importing it). `make docs` builds it into
# build/site with --strict, so a broken link, a missing page or a docstring it cannot read
# fails the build; `.venv/bin/mkdocs serve` shows it while editing.
site_name: xaer
site_description: Explanation-aware experience replay (XAER) in rule-dense environments
docs_dir: docs
site_dir: build/site
# pages as training.html, so the built site also reads from disk (file://)
use_directory_urls: false
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_submodules: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
nav:
  - Home: index.md
  - Installing: install.md
  - Guides:
      - Cultures: cultures.md
      - "Environments: GridDrive": envs.md
      - GraphDrive: graphdrive.md
      - Replay buffers: replay.md
      - Agents: agents.md
      - Training runs: training.md
      - Explainers: explainers.md
      - "Tutorial: your own culture": own_culture.md
      - Stable-Baselines3: sb3.md
  - Experiments:
      - Scoring, tables, plots: experiments.md
      - Reproducing the paper: reproduction.md
      - Benchmarks: benchmarks.md
      - Design and sources: design.md
  - API reference:
      - xaer.cultures: api/cultures.md
      - xaer.envs: api/envs.md
      - xaer.replay: api/replay.md
      - xaer.agents: api/agents.md
      - xaer.training: api/training.md
      - xaer.analysis: api/analysis.md
      - xaer.grid: api/grid.md
      - xaer.integrations.sb3: api/sb3.md
      - xaer.wrappers: api/wrappers.md
      - xaer.explainers: api/explainers.md
