site_name: s2contact-bench
site_description: Benchmark harness for 3D hand-object contact estimation (S2Contact, ECCV 2022)
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Commands: commands.md
  - The problem:
      - Backbones: backbones.md
      - Hands, objects, contact and metrics: geometry.md
      - Datasets and worlds: datasets.md
      - World variants: world.md
      - Real data: real-data.md
  - Training and inference:
      - Training: training.md
      - Semi-supervised S2Contact: semi-supervised.md
      - Refinement and evaluation: refinement.md
  - The harness:
      - Experiments and overrides: experiments.md
      - Tables, figures and claims: tables.md
      - Power and the sweep's budget: power.md
      - Results: results.md
      - Cost: cost.md
      - Reproducibility: reproducibility.md
  - Development:
      - Adding a backbone: adding-a-backbone.md
      - Tests and benchmarks: tests.md
      - Layout: layout.md
      - Reference facts: reference.md
      - "Research: a faithful world": research-faithful-world.md
  - API:
      - backbones: api/backbones.md
      - s2contact.hand: api/hand.md
      - s2contact.geometry: api/geometry.md
      - s2contact.data: api/data.md
      - s2contact.refine: api/refine.md
      - s2contact.train: api/train.md
      - s2contact.util: api/util.md
      - bench: api/bench.md

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_submodules: false
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: false
