# pre-commit install  (once per clone; then ruff runs on every commit, as `make lint` does)
# The hooks call the ruff of the active environment (.venv after `make test`), so they need no
# download and use the same ruff version as CI.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: python -m ruff check --force-exclude
        language: system
        types_or: [python, pyi, jupyter]
      - id: ruff-format
        name: ruff format --check
        entry: python -m ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
