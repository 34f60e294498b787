# The docs site: `make docs` builds it with warnings as errors (`mkdocs build --strict`), which
# also fails on a link between pages that leads nowhere. The pages are docs/*.md; the API
# reference is generated from the package's docstrings by mkdocstrings.
site_name: krang-env
site_description: Krang, a two-wheeled balancing robot, as a fast Rust-backed Gymnasium environment
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  # The benchmark page shows the README's success table without a second copy of it.
  - pymdownx.snippets:
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            # The docstrings are Google style (Args:, Returns:). The native classes document
            # their constructor's arguments on the class, whose signature griffe reads as
            # (*args), and a few entries name two arguments at once ("obs_mean, obs_var"):
            # neither is a fault of the text, so neither is a warning here.
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            filters: ["!^_[^_]", "!^__(doc|module)__$"]
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true

nav:
  - Home: index.md
  - The model: physics.md
  - The environment: environment.md
  - Actuation: actuation.md
  - Backlash: backlash.md
  - Sensors: sensors.md
  - A robot as built: realism.md
  - Vector envs and processes: vector.md
  - Control and rollout: control.md
  - Scenarios and evaluation:
      - Overview: evaluation.md
      - Scenarios: scenarios.md
      - Tuning: tuning.md
      - The report reproduced: report/report.md
  - Learned balancers: learned.md
  - Ray and RLlib: rllib.md
  - The benchmark: benchmark.md
  - Development: development.md
  - API:
      - krang_env: api/krang_env.md
      - krang_env.control.policies: api/policies.md
      - krang_env.evaluation: api/evaluation.md
      - krang_env.studies.comparison: api/comparison.md
      - krang_env.integrations.sb3: api/sb3.md
      - krang_env.training: api/training.md
      - krang_env.learned: api/learned.md
      - krang_env.envs: api/envs.md
      - krang_env.evaluation.scenarios: api/scenarios.md
      - krang_env.control.rollouts: api/rollouts.md
      - krang_env.control.settling: api/settling.md
