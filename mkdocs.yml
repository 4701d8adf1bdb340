site_name: PAWS Studio
site_description: Collect pairwise human preferences over robot behaviour in the browser and train policies with PAWS.
docs_dir: docs
site_dir: site
strict: true
repo_name: paws-studio
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}
hooks:
  - docs/hooks.py
exclude_docs: |
  hooks.py
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 3
            docstring_style: google
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Labelling: labelling.md
  - Training: training.md
  - Data formats: data-formats.md
  - HTTP API: api.md
  - Deployment: deployment.md
  - Development: development.md
  - Python reference: reference.md
  - Results:
      - Reproduction: results/reproduction.md
      - Table 1, ten tasks: results/ten-tasks.md
      - Table 2, locomotion: results/locomotion.md
      - Active selection: results/active-selection.md
      - Behaviour levels: results/behaviour-levels.md
      - Performance: results/performance.md
