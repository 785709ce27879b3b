site_name: softarm
site_description: FMI 2.0 co-simulation components for a soft robot arm with antagonistic McKibben muscles
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  gen_fmu_reference.py
nav:
  - Getting started: index.md
  - User guide:
      - Running a study: guide/run.md
      - Scenarios and system descriptions: guide/scenarios.md
      - Connections, units and swapping a component: guide/connections.md
      - Sweeps: guide/sweeps.md
  - Model and controller: model.md
  - FMU reference: reference/fmus.md
  - Other FMI hosts: hosts.md
  - Reliability: reliability.md
  - Performance: performance.md
  - Development: development.md
