site_name: magchain
site_description: Statics, planning, design studies and navigation for magnetic ball chain robots
docs_dir: docs
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The model and its physics: model.md
  - Scene files: scenes.md
  - JSON outputs: json.md
  - The command line: cli.md
  - Methods and speed: methods.md
  - Planning: planning.md
  - Designs and workspace: designs.md
  - Model rungs and auto: fidelity.md
  - Navigation: navigation.md
  - Fitting: fitting.md
  - API reference: api.md
exclude_docs: |
  bench/*.md
  bench/*.csv
  bench/*.json
markdown_extensions:
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            show_source: false
            heading_level: 2
validation:
  links:
    anchors: warn
