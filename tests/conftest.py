"""Shared test set-up. The tests are laid out like the packages (tests/<package part>/, a
tests/cli/ for the ``batmobility`` command, tests/bench/ for the benchmarks,
tests/test_architecture.py for the import rules). Helpers that several folders use live in
``tests/helpers.py``: this conftest puts its folder on ``sys.path`` (pytest's default
``prepend`` import mode), so any test module may ``from helpers import ...``."""
