# `pre-commit install` once; then every commit is linted. The hooks run the ruff of the project's
# test extra (`pip install -e ".[test]"`), so they need no download; the test suite runs the same
# check (tests/test_lint.py), so CI enforces it too.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (lint and import order)
        entry: ruff check --fix
        language: system
        types: [python]
