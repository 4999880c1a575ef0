# The documentation site: `pip install ".[docs]" && mkdocs build --strict` (tests/test_docs.py
# runs that build and every python and bash block of the pages).
site_name: nhcodegen
site_description: Verified adaptive robust controllers for nonholonomic robots, generated
repo_name: nhcodegen
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    scheme: default
extra_css:
  - stylesheets/extra.css
# the CLI reference is rendered from codegen.cli.build_parser at build time, so it cannot drift
hooks:
  - docs/hooks/cli_reference.py
exclude_docs: |
  hooks/
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - "Tutorial: your own robot": tutorial/your-own-robot.md
  - How-to:
      - Add a model (what verify says): how-to/add-a-model.md
      - Goals, limits and monitoring: how-to/goals-limits-monitoring.md
      - Planned maneuvers and tracking: how-to/planned-maneuvers.md
      - Sweeps and Dask: how-to/sweeps.md
      - The C library: how-to/c-library.md
      - FMUs: how-to/fmu.md
      - MuJoCo: how-to/mujoco.md
      - Add a control law or a backend: how-to/extend.md
  - Reference:
      - Spec format: reference/spec-format.md
      - Command line: reference/cli.md
      - Python API: reference/python-api.md
      - The generated package: reference/generated-package.md
      - metadata.json: reference/metadata.md
      - Runs, figures and names: reference/outputs.md
      - Bundled models: reference/bundled-models.md
      - Renames in this release: reference/renames.md
  - Explanation:
      - The paper's method: explanation/method.md
      - What is proven, what is measured: explanation/proven-and-measured.md
      - Errata and decisions: errata.md
      - Security model: explanation/security.md
      - Benchmarks: explanation/benchmarks.md
      - Tests: explanation/tests.md
