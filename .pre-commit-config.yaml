# `pip install pre-commit && pre-commit install`: the same gate CI runs first (.ci/lint-source).
repos:
  - repo: local
    hooks:
      - id: fmt
        name: formatters (cargo fmt, ruff format, ruff --fix)
        entry: make fmt
        language: system
        pass_filenames: false
      - id: lint
        name: lint gate (rustfmt, clippy -D warnings, ruff, mypy)
        entry: make lint
        language: system
        pass_filenames: false
