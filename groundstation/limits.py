"""Request size limit (ASGI middleware): bodies over ``max_bytes`` never reach a route.

A declared ``Content-Length`` above the limit is answered 413 at once; a chunked body is
counted as it arrives and the request is cut off (the route sees a disconnect) once it passes
the limit. WebSocket message sizes are limited by uvicorn (``ws_max_size``) and the protocol.
"""

from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send


class BodyLimit:
    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None:
            if not declared.isdigit():
                await _reply(send, 400, f"Content-Length {declared[:20]!r} is not a number")
                return
            if int(declared) > self.max_bytes:
                await _reply(
                    send,
                    413,
                    f"request body of {int(declared)} bytes exceeds the "
                    f"{self.max_bytes}-byte limit",
                )
                return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    return {"type": "http.disconnect"}
            return msg

        await self.app(scope, counted, send)


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers: list[Any] = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
    ]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
