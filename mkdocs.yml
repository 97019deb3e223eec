site_name: equilibrist
site_description: The robot-equilibrist (Golubev 2002) - model, analysis, controller design, simulation
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - How-to:
      - Design a controller: howto/design.md
      - Simulate: howto/simulate.md
      - python-control: howto/python-control.md
      - Gymnasium: howto/gymnasium.md
  - Steps (RK4, Tsit5): steps.md
  - Regions of attraction: regions.md
  - Better controllers: controllers.md
  - Robustness: robustness.md
  - Sensors and output feedback: sensors.md
  - Manoeuvres: manoeuvres.md
  - C controllers and MuJoCo: export.md
  - Hardware in the loop: hil.md
  - Identify your robot: identification.md
  - From the datasheet to balance: commissioning.md
  - Errata: errata.md
  - Architecture: architecture.md
  - API reference:
      - api/index.md
      - params and errors: api/params.md
      - model: api/model.md
      - analysis: api/analysis.md
      - design: api/design.md
      - sim: api/sim.md
      - runs: api/runs.md
      - region: api/region.md
      - robust: api/robust.md
      - viz: api/viz.md
      - interop: api/interop.md
      - export and hil: api/export.md
      - experiments: api/experiments.md
      - manoeuvres and findings: api/manoeuvre.md
      - ident: api/ident.md
      - commissioning: api/commission.md
      - reproduce: api/reproduce.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
