# pre-commit hooks: the checks of the test command (scripts/test.sh), with the project venv's
# own tools (.venv/, made by scripts/bootstrap.sh), so they match CI's versions exactly.
#     bash scripts/bootstrap.sh && .venv/bin/python -m pip install pre-commit  # or pipx
#     pre-commit install                     # run ruff and mypy on every commit
#     pre-commit run --all-files             # once over the whole tree
#     pre-commit run --hook-stage manual pytest   # the pytest suite as well (minutes)
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: mypy
        name: mypy (strict, the files listed in pyproject.toml)
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
        require_serial: true
      - id: pytest
        name: pytest (the suite of scripts/test.sh)
        entry: bash -c 'source scripts/env.sh && pytest -q tests'
        language: system
        pass_filenames: false
        always_run: true
        stages: [manual]
