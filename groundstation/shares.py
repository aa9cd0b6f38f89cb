"""Short-lived links to one recording, for viewers that cannot send a header.

``rerun http://station/api/recordings/shared/<key>/<name>.rrd`` opens a recording in the rerun
viewer, which fetches the URL without an ``Authorization`` header. A viewer or operator asks
for such a link (:meth:`RecordingShares.create`); the key is random (192 bits), names one
recording only, is not a token (it grants reading that one file and nothing else) and expires
after ``ttl_s``; at most ``max_keys`` are live (the oldest is forgotten first). The key does
travel in a URL (and so in the access log): that is the price of a viewer without headers,
bounded by the expiry.
"""

from __future__ import annotations

import secrets
import time
from dataclasses import dataclass, field


@dataclass
class RecordingShares:
    ttl_s: float = 600.0
    """How long a link works, s."""
    max_keys: int = 64
    _keys: dict[str, tuple[str, float]] = field(default_factory=dict)  # key -> (name, expiry)

    def create(self, name: str) -> str:
        """A new key for recording ``name``."""
        self._expire()
        while len(self._keys) >= self.max_keys:
            del self._keys[next(iter(self._keys))]
        key = secrets.token_urlsafe(24)
        self._keys[key] = (name, time.monotonic() + self.ttl_s)
        return key

    def allows(self, key: str, name: str) -> bool:
        """True when ``key`` is live and was made for ``name``."""
        self._expire()
        found = None
        for k, (n, _) in self._keys.items():  # constant time over the live keys
            if secrets.compare_digest(k.encode(), key.encode()):
                found = n
        return found == name

    def _expire(self) -> None:
        now = time.monotonic()
        for k in [k for k, (_, t) in self._keys.items() if t <= now]:
            del self._keys[k]
