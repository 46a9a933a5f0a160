site_name: rins-cal
site_description: Dual-axis rotational INS simulation, factor-graph calibration, Kalman alignment and error budgets
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The paper, reproduced: reproducing-jo2023.md
  - Error budget: budget.md
  - Realistic instrument:
      - The simulator's instrument: instrument.md
      - Budget of a realistic RINS: realistic-instrument.md
      - Allan analysis: allan.md
  - Calibration: calibration.md
  - Calibration on realistic data, measured: realistic-calibration.md
  - Calibrate your RINS (tutorial): calibrate-your-rins.md
  - Procedure design: procedure-design.md
  - Alignment: alignment.md
  - Moored alignment: alignment-moored.md
  - Base motion files: base-motion.md
  - Navigation: navigation.md
  - Linear error engine: linear-engine.md
  - File formats: file-formats.md
  - Benchmarks: benchmarks.md
  - API reference:
      - Overview: api/index.md
      - Command line: api/cli.md
      - Units and input files: api/config.md
      - Earth, schemes, scenarios: api/model.md
      - Simulation and datasets: api/simulate.md
      - Calibration (fit): api/fit.md
      - Alignment: api/alignment.md
      - Navigation and linear engine: api/navigate.md
      - Budget and parallel runs: api/budget.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
validation:
  links:
    not_found: warn
    absolute_links: info
    unrecognized_links: info
  nav:
    omitted_files: warn
    not_found: warn
