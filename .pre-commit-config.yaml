# pre-commit (https://pre-commit.com): `pip install pre-commit && pre-commit install` runs these hooks on every
# commit; `.ci/run` runs the same checks (ruff check, ruff format --check, mypy udesmc) on the whole tree.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
  - repo: https://github.com/codespell-project/codespell
    rev: v2.4.3
    hooks:
      - id: codespell
        additional_dependencies: [tomli]
  - repo: local
    hooks:
      - id: mypy
        name: mypy udesmc
        entry: mypy udesmc
        language: system  # the mypy of the active venv (the lint extra), as .ci/run runs it
        # the package or mypy's config ([tool.mypy] in pyproject.toml) changed: check the whole package
        files: ^(udesmc/.*\.py|pyproject\.toml)$
        pass_filenames: false
