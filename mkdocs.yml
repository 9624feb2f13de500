site_name: fem-couette
site_description: Finite elements for dense granular flow in the split-bottom Couette cell
docs_dir: docs
site_dir: build/docs
strict: true
theme:
  name: mkdocs
hooks:
  - docs/hooks.py
nav:
  - Overview: index.md
  - The model: model.md
  - Command line: cli.md
  - Scenes: scenes.md
  - Cells: cells.md
  - Output: output.md
  - Studies: studies.md
  - Python API: api.md
  - Demos: demos.md
  - Verification: verification.md
  - Robustness: robustness.md
  - Performance: performance.md
  - Layout of the code: layout.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
