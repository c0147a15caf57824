docs_dir: docs
hooks:
- docs/support/hooks.py
markdown_extensions:
- admonition
- tables
- toc:
    permalink: true
- pymdownx.superfences
- pymdownx.details
- pymdownx.snippets:
    base_path:
    - .
    check_paths: true
- pymdownx.arithmatex
nav:
- Getting started: index.md
plugins:
- search
- markdown-exec
- mkdocstrings:
    handlers:
      python:
        options:
          docstring_style: google
          heading_level: 3
          members_order: source
          separate_signature: true
          show_root_full_path: false
          show_root_heading: true
          show_signature_annotations: false
          show_source: false
        paths:
        - src
repo_name: tetherjax
site_description: In-plane stability of a tethered subsatellite in a density-graded
  atmosphere, as differentiable batched JAX kernels
site_name: tetherjax
strict: true
theme:
  features:
  - navigation.sections
  - navigation.top
  - content.code.copy
  name: material
  palette:
  - primary: indigo
    scheme: default
