site_name: softarm
site_description: FMI 2.0 co-simulation components for a soft robot arm with antagonistic McKibben muscles
docs_dir: docs
strict: true
theme:
  name: material
  # the reader's own fonts: the site fetches nothing from another server (readable with no network)
  font: false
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
  # maths as TeX, $...$ inline and $$...$$ displayed, typeset by MathJax served by the site itself
  - pymdownx.arithmatex:
      generic: true
hooks:
  # copies MathJax from the installed docs extra into site/assets/mathjax/ after each build
  - docs/mathjax_assets.py
extra_javascript:
  - javascripts/mathjax.js
  - assets/mathjax/tex-chtml.js
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  gen_fmu_reference.py
  mathjax_assets.py
nav:
  - Getting started: index.md
  - User guide:
      - Installing: guide/installing.md
      - Running a study: guide/run.md
      - The Python API: guide/python-api.md
      - Scenarios and system descriptions: guide/scenarios.md
      - Connections, units and swapping a component: guide/connections.md
      - SSP archives: guide/ssp.md
      - Sweeps: guide/sweeps.md
      - Snapshots: guide/snapshots.md
      - Qualifying a component: guide/qualify.md
      - Each FMU on its own: guide/fmus-standalone.md
      - Native C FMUs: guide/native-fmus.md
      - Linearising the plant: guide/linearize.md
      - FMI 3.0 FMUs: guide/fmi3-fmus.md
      - FMI 3.0 components in the master: guide/fmi3-master.md
      - Results and recovery: guide/results-and-recovery.md
  - Model and controller: model.md
  - FMU reference: reference/fmus.md
  - Other FMI hosts: hosts.md
  - Reliability:
      - What a run guarantees: reliability.md
      - How the FMUs answer bad calls: guide/reliability-details.md
  - Performance: performance.md
  - Development: development.md
