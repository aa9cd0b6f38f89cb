"""Per-vehicle agent keys: a vehicle is enrolled with a random key, and only a hello that
carries that vehicle's key is admitted as that vehicle.

``<data_dir>/vehicle_keys.toml`` (0600, written atomically) maps each enrolled
``vehicle_id`` to the SHA-256 digest of its key and the enrolment time (Unix s); the key
itself is shown once, by ``batmobility vehicles enrol <id>``, and never stored. Keys are 43
URL-safe characters (256 random bits), so a plain digest is enough and a leaked file gives
no key. The file is read at each check, so an enrolment or a revocation made by the CLI
while the station runs takes effect at the next hello (and within ``KEY_RECHECK_S`` for a
connected vehicle, see ``api/routes/agent.py``).
"""

from __future__ import annotations

import hashlib
import logging
import re
import secrets
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from groundstation.files import PRIVATE, make_private, write_atomic
from onboard_agent.errors import ConfigError
from onboard_agent.protocol import NAME_PATTERN
from onboard_agent.tomlio import read_toml

log = logging.getLogger(__name__)
KEYS_FILE = "vehicle_keys.toml"
MIN_KEY_CHARS = 32
_DUMMY = hashlib.sha256(b"not an enrolled vehicle").hexdigest()


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


@dataclass(frozen=True)
class VehicleKeys:
    """The enrolment file of one station."""

    path: Path

    @classmethod
    def in_dir(cls, data_dir: Path) -> VehicleKeys:
        return cls(data_dir / KEYS_FILE)

    def _read(self) -> dict[str, dict[str, Any]]:
        if not self.path.exists():
            return {}
        make_private(self.path)
        vehicles = read_toml(self.path).get("vehicles", {})
        if not isinstance(vehicles, dict):
            raise ConfigError("'vehicles' must be a table", str(self.path))
        return vehicles

    def _write(self, vehicles: dict[str, dict[str, Any]]) -> None:
        write_atomic(self.path, tomli_w.dumps({"vehicles": vehicles}), PRIVATE)

    def enrolled(self) -> dict[str, float]:
        """Enrolled vehicle ids and their enrolment times (Unix s)."""
        return {vid: float(v.get("enrolled_at", 0.0)) for vid, v in sorted(self._read().items())}

    def enrol(self, vehicle_id: str, key: str | None = None) -> str:
        """Enrol (or re-key) ``vehicle_id``; returns its key (a new random one by default,
        or ``key``, at least 32 characters, when provisioning from elsewhere)."""
        if not re.fullmatch(NAME_PATTERN, vehicle_id):
            raise ConfigError(f"vehicle id {vehicle_id[:80]!r}: use 1-40 of A-Z a-z 0-9 _ . -")
        key = key if key is not None else secrets.token_urlsafe(32)
        if not MIN_KEY_CHARS <= len(key) <= 256:
            raise ConfigError(f"vehicle key: {len(key)} characters, must be 32..256")
        vehicles = self._read()
        vehicles[vehicle_id] = {"sha256": _digest(key), "enrolled_at": time.time()}
        self._write(vehicles)
        return key

    def revoke(self, vehicle_id: str) -> bool:
        """Remove ``vehicle_id``'s key; False if it was not enrolled."""
        vehicles = self._read()
        if vehicles.pop(vehicle_id, None) is None:
            return False
        self._write(vehicles)
        return True

    def check(self, vehicle_id: str, key: str) -> bool:
        """True when ``key`` is ``vehicle_id``'s key (constant time in the key)."""
        try:
            entry = self._read().get(vehicle_id)
        except ConfigError as exc:
            log.error("vehicle keys unreadable, every vehicle refused: %s", exc)
            return False
        stored = entry.get("sha256") if isinstance(entry, dict) else None
        expected = stored if isinstance(stored, str) else _DUMMY
        return secrets.compare_digest(_digest(key), expected) and stored is not None
