# The documentation site: `pip install -e '.[docs]' && mkdocs build --strict` writes site/ (git-ignored);
# `mkdocs serve` serves it with live reload. The pages are the Markdown files of docs/ and the README
# (docs/index.md includes it); the API reference (docs/api/) is generated from the numpy docstrings.
# The build fetches nothing and the site loads nothing from the network (tests/test_docs_site.py).
site_name: udesmc
site_description: MuJoCo testbed for sliding mode control with an uncertainty and disturbance estimator
docs_dir: docs
site_dir: site
# docs/ holds the figures' scripts too: they are published beside the pages (linked from them)
exclude_docs: |
  __pycache__/

theme:
  name: material
  # no web fonts: Material would link Google Fonts; the site uses the reader's system fonts instead
  font: false
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - search.highlight
    - toc.follow
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      primary: indigo
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      primary: indigo
      toggle:
        icon: material/brightness-4
        name: Light mode

extra_css:
  - stylesheets/extra.css

# links that leave docs/ (the model card, the notebook, example files) become pages or files of the site
hooks:
  - tools/docs_site.py

plugins:
  - search
  # README.md as the home page, its links rewritten relative to docs/index.md
  - include-markdown
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings' Sphinx roles (:func:`name`) become links or code, a literal block's "::" a ":"
            extensions:
              - tools/docs_roles.py:SphinxMarkup
            docstring_style: numpy
            docstring_section_style: table
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true
            members_order: source
            filters: public
            show_if_no_docstring: false
            heading_level: 2
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            summary: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
      # GitHub's anchors (docs link to headings as github.com computes them)
      slugify: !!python/object/apply:pymdownx.slugs.slugify
        kwds:
          case: lower
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences

nav:
  - Home: index.md
  - Using the testbed:
      - The recording: recording.md
      - Control laws: control-laws.md
      - The status rule: status-rule.md
      - Real rig's sensor chain: rig-sensor-chain.md
      - Calibrating to a rig: identification.md
      - Estimators on the rig chain: estimation.md
      - Reports and figures: reports.md
  - Model and paper:
      - Rig parameters: rig-parameters.md
      - Model card: repo/models/rotflex.md
      - Section 5 analysis: section5.md
      - Chatter metrics: chatter-metrics.md
      - Paper errata: paper-errata.md
      - Assumptions: assumptions.md
  - Design:
      - Architecture: architecture.md
      - Changelog: repo/CHANGELOG.md
  - API reference:
      - api/index.md
      - Configuration: api/configuration.md
      - Running and results: api/running.md
      - Controllers: api/control.md
      - Plants, rig and effects: api/plants.md
      - Metrics: api/metrics.md
      - Errors and process settings: api/errors.md
