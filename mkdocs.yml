site_name: coopac
site_description: Competitive-cooperative actor-critic reinforcement learning in JAX
docs_dir: docs
strict: true
theme:
  name: material
  features: [content.code.copy, navigation.sections]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Methods: methods.md
  - Algorithms: algorithms.md
  - Command line: cli.md
  - Your own method and env: extending.md
  - Run directory: run-directory.md
  - Reading results: reading-results.md
  - Results on MuJoCo: results-mujoco.md
  - On a Ray cluster: cluster.md
  - Reliability: reliability.md
  - Performance: performance.md
  - Python API: api.md
  - Development: development.md
exclude_docs: |
  hooks/
  mujoco/**/*.tex
  mujoco/**/*.csv
hooks:
  - docs/hooks/cli_reference.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
