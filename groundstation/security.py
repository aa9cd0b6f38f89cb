"""Tokens and roles of people: viewer (read telemetry), operator (also send commands).

Vehicles do not use these tokens: each has its own key (:mod:`groundstation.enrolment`).
Tokens are compared in constant time against both, so the time taken does not tell which
one (if any) nearly matched. Tokens never appear in URLs: REST uses
``Authorization: Bearer``, browsers' WebSockets the ``bearer, <token>`` subprotocol pair.
"""

from __future__ import annotations

import enum
import secrets
from dataclasses import dataclass

import tomli_w

from groundstation.files import PRIVATE, make_private, write_atomic
from groundstation.settings import Settings
from onboard_agent.errors import ConfigError
from onboard_agent.tomlio import read_toml

ROLES = ("operator", "viewer")


class Role(enum.IntEnum):
    """Larger values may do more."""

    VIEWER = 1
    OPERATOR = 2


@dataclass(frozen=True)
class Tokens:
    operator: str
    viewer: str

    def role_of(self, token: str | None) -> Role | None:
        """The role ``token`` grants, or None; constant time over both."""
        if not token:
            return None
        given = token.encode()
        found = None
        for role, value in ((Role.OPERATOR, self.operator), (Role.VIEWER, self.viewer)):
            if secrets.compare_digest(given, value.encode()):
                found = role
        return found


def load_tokens(settings: Settings) -> tuple[Tokens, list[str]]:
    """Tokens from the settings, else from ``<data_dir>/tokens.toml``, else newly generated.

    Returns the tokens and the names of those generated now (to be printed once). An existing
    ``tokens.toml`` that others can read is set to 0600 first, with a logged warning.
    """
    path = settings.data_dir / "tokens.toml"
    stored: dict[str, object] = {}
    if path.exists():
        make_private(path)
        stored = read_toml(path)
    values: dict[str, str] = {}
    generated: list[str] = []
    for name in ROLES:
        configured = getattr(settings, f"{name}_token")
        value = stored.get(name)
        if configured is not None:
            values[name] = configured.get_secret_value()
        elif isinstance(value, str) and len(value) >= 16:
            values[name] = value
        else:
            values[name] = secrets.token_urlsafe(24)
            generated.append(name)
    if len(set(values.values())) != len(values):
        raise ConfigError("operator and viewer tokens must differ", str(path))
    for name, token in values.items():
        if len(token) < 16:
            raise ConfigError(f"{name}_token: {len(token)} characters, at least 16 needed")
    if generated:
        kept = {n: values[n] for n in ROLES if n in generated or n in stored}
        write_atomic(path, tomli_w.dumps(kept), PRIVATE)
    return Tokens(**values), generated
