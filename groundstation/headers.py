"""Security headers on every HTTP response (ASGI middleware; WebSockets pass untouched).

- ``Content-Security-Policy`` on the dashboard: scripts, styles, images and connections from
  the station's own origin only (WebSockets included), the one inline import map allowed by
  its hash, no plugins, no framing, no ``<base>`` tricks. The proxied 3D view (``/viz/``,
  viser's own bundle) gets no CSP of ours, only the headers below.
- ``X-Frame-Options: DENY`` and ``frame-ancestors 'none'``: no page of the station can be
  framed (clickjacking of the LAND button).
- ``Referrer-Policy: no-referrer``, ``X-Content-Type-Options: nosniff``.
"""

from __future__ import annotations

import base64
import hashlib
import re
from pathlib import Path

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

COMMON = {
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
}


def inline_script_hashes(index_html: Path) -> list[str]:
    """CSP hash sources (``'sha256-...'``) of the inline scripts of the dashboard page."""
    if not index_html.exists():
        return []
    bodies = re.findall(r"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", index_html.read_text(),
                        flags=re.S)
    return [
        "'sha256-" + base64.b64encode(hashlib.sha256(b.encode()).digest()).decode() + "'"
        for b in bodies
    ]


def dashboard_csp(index_html: Path) -> str:
    scripts = " ".join(["'self'", *inline_script_hashes(index_html)])
    return (
        f"default-src 'self'; script-src {scripts}; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
        "frame-ancestors 'none'"
    )


class SecurityHeaders:
    def __init__(self, app: ASGIApp, csp: str) -> None:
        self.app = app
        self.csp = csp

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        proxied = scope["path"].startswith("/viz")

        async def add_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in COMMON.items():
                    headers.setdefault(name, value)
                if not proxied:
                    headers.setdefault("Content-Security-Policy", self.csp)
            await send(message)

        await self.app(scope, receive, add_headers)
