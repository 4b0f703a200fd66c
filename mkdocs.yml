site_name: idm_jax
site_description: A differentiable JAX model of the piezoelectric impact drive mechanism
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

# raw outputs kept beside the figures (the pages quote them) and the griffe extension
exclude_docs: |
  figures/*.md
  design/*.md
  *.py

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - Data formats: data-formats.md
  - Identification: identification.md
  - Missing physics:
      - Diagnosis: diagnosis.md
      - Physics outside the library: learned-term.md
      - The spring–slider: spring-slider.md
  - Waveform design: design.md
  - Performance: performance.md
  - Benchmark results: benchmarks.md
  - Command line: cli.md
  - API reference:
      - api/index.md
      - Simulation: api/simulation.md
      - Model and parameters: api/model.md
      - Waveforms: api/waveforms.md
      - Batches and sharding: api/batch.md
      - Data: api/data.md
      - Identification: api/identification.md
      - Design and compensation: api/design.md
      - Diagnosis: api/diagnosis.md
      - Errors: api/errors.md
  - Development: development.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/griffe_rst_roles.py:RstRoles
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            docstring_style: google
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
