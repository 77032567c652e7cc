# pre-commit: the same checks as .ci/run, with the tools of the project's own environment
# (`pip install -e '.[test,dev]'`, then `pre-commit install`); nothing is downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: mypy
        name: mypy (math packages)
        entry: mypy
        language: system
        pass_filenames: false
        files: ^(daemon/assist|robot_sim|device_sim)/.*\.py$
