site_name: scenediffuser-harness
site_description: >-
  A MuJoCo evaluation harness for scene-conditioned grasp generation and arm planning,
  following SceneDiffuser's protocols, with TorchRL and dm_control environments.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.highlight
    - content.code.copy

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

# a broken link, anchor or reference fails `mkdocs build --strict`
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings here are free prose, not Google or NumPy sections
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Install and tests: install.md
  - The grasp benchmark:
      - Protocols and metrics: protocols.md
      - "Scoring the field's datasets": datasets.md
      - Objects and splits: objects.md
      - The data engine: data-engine.md
  - The clutter benchmark: clutter.md
  - The navigation benchmark: navigation.md
  - Models and training: models.md
  - Results: results.md
  - Speed and Ray: speed.md
  - MuJoCo Warp on a GPU: warp.md
  - TorchRL and dm_control: torchrl.md
  - Scenes, videos and reports: scenes.md
  - Bring your own model: plugins.md
  - Architecture: ARCHITECTURE.md
  - API reference:
      - harness.api: reference/api.md
      - harness.contract: reference/contract.md
      - harness.registry: reference/registry.md
      - The grasp benchmark: reference/grasp.md
      - The clutter benchmark: reference/arm.md
      - The navigation benchmark: reference/nav.md
      - Environments: reference/envs.md
      - The Warp backend: reference/warp.md
      - Hands and objects: reference/sim.md
      - policies: reference/policies.md
