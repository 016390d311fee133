site_name: swarm
site_description: Formation maneuvers through narrow passages (Fang & Xie), flown by MuJoCo quadrotors
docs_dir: docs
exclude_docs: |
  hooks/

nav:
  - Getting started: index.md
  - Scenario files: scenarios.md
  - The planner: planner.md
  - The world: world.md
  - Maneuver design: design.md
  - Disturbances and sweeps: disturbances.md
  - Video and figures: media.md
  - From simulation to a fleet: lab.md
  - Benchmarks: benchmarks.md
  - Development: development.md
  - Reference:
      - Commands: cli.md
      - Metrics: metrics.md
      - Python API: api.md

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

hooks:
  - docs/hooks/generated.py
  - docs/hooks/renders.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: auto
            docstring_options:
              per_style_options:
                google: {warn_unknown_params: false, warn_missing_types: false}
                numpy: {warn_unknown_params: false, warn_missing_types: false}
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
