site_name: hmas-mj
site_description: A MuJoCo testbed for secure, collision-free formation control of UAV/UGV teams
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            docstring_style: google
            members_order: source
nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Scenario reference: scenario_reference.md
  - Outputs: outputs.md
  - Python API and plug-ins: python_api.md
  - How-to:
      - Plug-ins: howto/plugins.md
      - A safety campaign: howto/campaign.md
      - A paper video: howto/video.md
      - The dm_env: howto/dm_env.md
  - Design decisions:
      - Physical layer: physical_layer.md
      - Cyber layer: cyber_layer.md
      - Privacy: privacy.md
      - Privacy schemes: privacy_schemes.md
      - Channel attacks: channel_attacks.md
      - Sensing: sensing.md
      - Plants: plants.md
      - Safety: safety_campaign.md
      - Performance: performance.md
      - Recordings: recordings.md
      - Sweeps: sweeps.md
      - Table I: table_i.md
      - Table II: table_ii.md
      - Architecture: architecture.md
  - Layout: layout.md
  - Errata: errata.md
  - Changelog: changelog.md
  - API reference: api.md
