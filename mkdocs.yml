site_name: vsgym
site_description: >-
  Eye-in-hand visual servoing research suite: camera models, analytic controllers,
  PyBullet Gymnasium environments and learning.
docs_dir: docs
site_dir: build/site
strict: true

theme:
  name: material
  font: false  # no Google Fonts: the site works offline (and in the browser test)
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    scheme: default
    primary: indigo

hooks:
  - docs/hooks/vsgym_docs.py

exclude_docs: |
  hooks/
  pypi.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/docs-api]
          options:
            extensions:
              - docs/hooks/griffe_lists.py:MarkdownLists
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Using it: usage.md
  - Environments:
      - Overview: envs/index.md
      # one page per registered id, added by docs/hooks/vsgym_docs.py
  - Controllers: controllers.md
  - Paper reproductions:
      - Tahri et al. 2010, Tables I and II: reproductions/tahri2010.md
      - Malis 2003, section 7 (zooming camera): reproductions/malis2003-zoom.md
      - Malis 2003, section 5 (robustness): reproductions/malis2003-robustness.md
      - Learned zoom control: reproductions/zoom-control.md
      - Residual RL and the robustness domain: reproductions/residual-rl.md
  - Training and results: training.md
  - Free-flying simulator: freecam.md
  - Rendering and detection: rendering.md
  - Scaling out: scaling.md
  - Failure behaviour: failures.md
  - Architecture and extending: architecture.md
  - API reference:
      - Core (vsgym): api/core.md
      - Controllers: api/controllers.md
      - Environments: api/envs.md
      - Training: api/training.md
  - References and citation: references.md
  - Changelog: changelog.md
