site_name: stepstone-gym
site_description: RABBIT on moving stepping stones - a Gymnasium environment, a robust CBF-CLF-QP safety filter, HZD and learned agents.
docs_dir: docs
# The generated tables are included into pages (snippets), not pages of their own.
exclude_docs: |
  results/*.md
site_dir: build/site
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Getting started: index.md
  - The method: method.md
  - The environment: env.md
  - The safety filter: filter.md
  - The paper's experiment: experiment.md
  - Agents, learning and evaluation: agents.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - Layout: layout.md
  - Command line: cli.md
  - Tutorial: tutorial.ipynb
  - Changelog: changelog.md
  - API reference:
      - stepstone_gym: api/stepstone_gym.md
      - safety_filter: api/safety_filter.md
      - agents: api/agents.md
markdown_extensions:
  - admonition
  - tables
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.superfences
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocs-jupyter:
      execute: true
      # executed at every build: the page shows what the code does now
      cache: false
      include: ["tutorial.ipynb"]
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
