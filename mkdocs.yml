site_name: clutch-gpc-codegen
site_description: Design, C code generation and bit-exact verification of a networked GPC for an electro-hydraulic wet clutch
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - toc.follow
    - content.code.copy
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - attr_list
  - admonition
nav:
  - Overview: index.md
  - User guide: guide.md
  - Commands: commands.md
  - Configuration: configuration.md
  - Controller step, exactly: controller-step.md
  - Fixed point: fixed-point.md
  - FMU for co-simulation: fmu.md
  - Verification: verification.md
  - HTML report: report.md
  - Campaigns: campaigns.md
  - Conventions and decisions: decisions.md
  - Results: results.md
  - Architecture: architecture.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
