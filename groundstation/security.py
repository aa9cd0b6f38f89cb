"""Tokens and roles: viewer (read telemetry), operator (also send commands), agent (a vehicle).

Tokens are compared in constant time against all three, so the time taken does not tell
which one (if any) nearly matched. Tokens never appear in URLs: REST uses
``Authorization: Bearer``, browsers' WebSockets the ``bearer, <token>`` subprotocol pair,
agents their hello message.
"""

from __future__ import annotations

import enum
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from groundstation.settings import Settings
from onboard_agent.errors import ConfigError
from onboard_agent.tomlio import read_toml

ROLES = ("operator", "viewer", "agent")


class Role(enum.IntEnum):
    """Larger values may do more; the agent role is only valid on the agent endpoint."""

    AGENT = 0
    VIEWER = 1
    OPERATOR = 2


@dataclass(frozen=True)
class Tokens:
    operator: str
    viewer: str
    agent: str

    def role_of(self, token: str | None) -> Role | None:
        """The role ``token`` grants, or None; constant time over all three."""
        if not token:
            return None
        given = token.encode()
        found = None
        for role, value in (
            (Role.OPERATOR, self.operator),
            (Role.VIEWER, self.viewer),
            (Role.AGENT, self.agent),
        ):
            if secrets.compare_digest(given, value.encode()):
                found = role
        return found


def load_tokens(settings: Settings) -> tuple[Tokens, list[str]]:
    """Tokens from the settings, else from ``<data_dir>/tokens.toml``, else newly generated.

    Returns the tokens and the names of those generated now (to be printed once).
    """
    path = settings.data_dir / "tokens.toml"
    stored = read_toml(path) if path.exists() else {}
    values: dict[str, str] = {}
    generated: list[str] = []
    for name in ROLES:
        configured = getattr(settings, f"{name}_token")
        if configured is not None:
            values[name] = configured.get_secret_value()
        elif isinstance(stored.get(name), str) and len(stored[name]) >= 16:
            values[name] = stored[name]
        else:
            values[name] = secrets.token_urlsafe(24)
            generated.append(name)
    if len(set(values.values())) != len(values):
        raise ConfigError("operator, viewer and agent tokens must all differ", str(path))
    for name, value in values.items():
        if len(value) < 16:
            raise ConfigError(f"{name}_token: {len(value)} characters, at least 16 needed")
    if generated:
        _write_private(path, {n: values[n] for n in ROLES if n in generated or n in stored})
    return Tokens(**values), generated


def _write_private(path: Path, data: dict[str, str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        tomli_w.dump(data, fh)
