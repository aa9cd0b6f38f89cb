"""User-facing errors.

Every error a user can cause with a config, a capture, a mission or a request is a
``UserError``: its message names the input, the field, the value and the limit, and the CLI
prints it without a traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """An error caused by user input; printed as ``error: <message>`` with exit code 2."""


class ConfigError(UserError):
    """A profile, board, .cfg or settings file breaks a limit or is inconsistent."""

    def __init__(self, problems: list[str] | str, source: str | None = None) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        if len(self.problems) == 1:
            msg = head + self.problems[0]
        else:
            msg = head + f"{len(self.problems)} problems:\n" + "\n".join(
                f"  - {p}" for p in self.problems
            )
        super().__init__(msg)
