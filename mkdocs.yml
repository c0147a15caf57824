site_name: tetherjax
site_description: In-plane stability of a tethered subsatellite in a density-graded atmosphere, as differentiable batched JAX kernels
repo_name: tetherjax
strict: true
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
hooks:
  - docs/support/hooks.py
plugins:
  - search
  - markdown-exec
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            signature_crossrefs: true
            separate_signature: true
            show_symbol_type_heading: true
            merge_init_into_class: true
            filters: ["!^_"]
            extensions:
              - docs/support/griffe_public_names.py:PublicNames
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.arithmatex
nav:
  - Getting started: index.md
  - Tutorials:
      - tutorials.md
      - My tether: tutorials/my-tether.md
      - My own model: tutorials/my-own-model.md
      - A billion-point map: tutorials/billion-point-map.md
  - The Note reproduced: paper.md
  - Stability maps: maps.md
  - Boundaries and gradients: boundaries.md
  - Nonlinear simulation: simulation.md
  - Criticality: criticality.md
  - Physical inputs and atmospheres: physics.md
  - Risk under uncertainty: risk.md
  - Your own model: models.md
  - Scale-out and stores: scale-out.md
  - Performance: performance.md
  - Reference:
      - Sweep-file schema: reference/sweep-files.md
      - Risk-file schema: reference/risk-files.md
      - Command line: reference/cli.md
      - Python API:
          - reference/api/index.md
          - The Note's kernels: reference/api/kernels.md
          - Boundaries and gradients: reference/api/boundaries.md
          - Criticality of the onset: reference/api/criticality.md
          - Sweeps, stores and maps: reference/api/sweeps.md
          - Nonlinear simulation: reference/api/simulation.md
          - Physical inputs and atmospheres: reference/api/physics.md
          - Risk under uncertainty: reference/api/risk.md
          - Your own model: reference/api/models.md
