"""WebSocket helpers shared by the agent and browser endpoints."""

from __future__ import annotations

from collections.abc import Coroutine
from typing import Any

import anyio
from starlette.websockets import WebSocket, WebSocketDisconnect


async def until_first(*coros: Coroutine[Any, Any, Any]) -> None:
    """Run the coroutines until one finishes (a disconnect, a closed socket), then cancel the
    rest. A peer that went away ends the group quietly; any other error propagates."""
    async with anyio.create_task_group() as tg:

        async def run(coro: Coroutine[Any, Any, Any]) -> None:
            try:
                await coro
            except (WebSocketDisconnect, OSError):
                pass
            finally:
                tg.cancel_scope.cancel()

        for coro in coros:
            tg.start_soon(run, coro)


async def until_disconnect(ws: WebSocket) -> None:
    """Read and ignore incoming frames until the peer goes away."""
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return


def same_origin(ws: WebSocket, allowed: list[str]) -> bool:
    """True when the handshake's ``Origin`` is the station's own (scheme, host and port of
    the request) or one of ``allowed``. A missing Origin is refused: only browsers carry
    cookies, and browsers always send it."""
    origin = ws.headers.get("origin")
    if origin is None:
        return False
    scheme = "https" if ws.url.scheme == "wss" else "http"
    host = ws.headers.get("host", "")
    return origin == f"{scheme}://{host}" or origin in allowed


async def send_frame(ws: WebSocket, frame: str | bytes) -> None:
    if isinstance(frame, bytes):
        await ws.send_bytes(frame)
    else:
        await ws.send_text(frame)
