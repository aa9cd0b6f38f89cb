"""The viser 3D view behind the station's own authentication.

viser has no authentication of its own, so it listens on 127.0.0.1 only and browsers reach it
through this reverse proxy at ``/viz/`` (HTTP and its WebSocket). A browser first calls
``POST /api/viz/session`` with its viewer or operator token; the answer sets an HttpOnly,
SameSite=Strict cookie scoped to ``/viz`` holding a random session key (the token itself is
never put in a cookie or URL). Requests to ``/viz/`` without a live session key get 401 and
never reach viser. Each token (viewer, operator) has its own ``SESSIONS_PER_TOKEN`` keys, the
oldest forgotten beyond that, so one token's holders cannot log out another's. Because the
cookie rides along with any request the browser makes, the WebSocket also checks ``Origin``
(the station's own, or one of ``cors_origins``): no other page can open it with the cookie.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import time
from typing import Any

import httpx
from fastapi import (
    APIRouter,
    HTTPException,
    Request,
    Response,
    WebSocket,
    WebSocketDisconnect,
    status,
)
from pydantic import BaseModel
from websockets.asyncio.client import connect

from groundstation.api.deps import AUTH_RESPONSES, StationDep, ViewerDep
from groundstation.api.ws import same_origin
from groundstation.station import Station

router = APIRouter(tags=["viz"])

COOKIE = "bm_viz"
PREFIX = "/viz/"
SESSION_S = 12 * 3600.0  # a viz session key lives this long
SESSIONS_PER_TOKEN = 64  # the oldest keys of a token are forgotten beyond this
FORWARDED = ("content-type", "cache-control", "etag", "last-modified")  # body arrives decoded


class Viz(BaseModel):
    viser_port: int | None  # viser's own port on the station host (127.0.0.1 only)
    path: str | None  # where browsers open the 3D view (after POST /api/viz/session)


def _valid(station: Station, key: str | None) -> bool:
    if not key:
        return False
    now = time.monotonic()
    found = False
    for store in station.viz_sessions.values():
        for k in [k for k, exp in store.items() if exp < now]:
            del store[k]
        found |= any(secrets.compare_digest(key.encode(), k.encode()) for k in store)
    return found


def _upstream(station: Station) -> int:
    if station.scene is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the 3D view is disabled (viser = false)")
    return station.scene.port


@router.get("/api/viz", responses=AUTH_RESPONSES)
def viz(_: ViewerDep, station: StationDep) -> Viz:
    """Where the 3D view is (nulls when it is disabled)."""
    if station.scene is None:
        return Viz(viser_port=None, path=None)
    return Viz(viser_port=station.scene.port, path=PREFIX)


DISABLED: dict[int | str, dict[str, Any]] = {404: {"description": "the 3D view is disabled"}}


@router.post("/api/viz/session", responses={**AUTH_RESPONSES, **DISABLED}, status_code=204)
def viz_session(role: ViewerDep, station: StationDep, response: Response) -> None:
    """Open a 3D-view session: sets the ``bm_viz`` cookie (HttpOnly, SameSite=Strict, path
    /viz) that the proxy at /viz/ requires."""
    _upstream(station)
    store = station.viz_sessions.setdefault(role, {})
    while len(store) >= SESSIONS_PER_TOKEN:
        del store[min(store, key=store.__getitem__)]
    key = secrets.token_urlsafe(32)
    store[key] = time.monotonic() + SESSION_S
    response.set_cookie(
        COOKIE, key, max_age=int(SESSION_S), path="/viz", httponly=True, samesite="strict"
    )
    response.status_code = 204


@router.get("/viz/{path:path}", include_in_schema=False)
async def viz_http(path: str, request: Request, station: StationDep) -> Response:
    """viser's HTTP side (the client page and its files), for a live viz session only."""
    if not _valid(station, request.cookies.get(COOKIE)):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "open the 3D view from the dashboard")
    port = _upstream(station)
    url = f"http://127.0.0.1:{port}/{path}"
    async with httpx.AsyncClient(timeout=10.0) as client:
        try:
            up = await client.get(url, params=request.query_params)
        except httpx.HTTPError as exc:
            why = f"3D view unreachable: {exc}"
            raise HTTPException(status.HTTP_502_BAD_GATEWAY, why) from None
    headers = {k: v for k, v in up.headers.items() if k.lower() in FORWARDED}
    return Response(up.content, up.status_code, headers=headers)


@router.websocket("/viz")  # the viser client drops the trailing slash of its page URL
@router.websocket("/viz/")
async def viz_ws(ws: WebSocket) -> None:
    """viser's WebSocket, relayed both ways, for a live viz session only."""
    station: Station = ws.app.state.station
    if not same_origin(ws, station.settings.cors_origins):
        await ws.close(code=4403, reason="cross-origin WebSocket refused")
        return
    if not _valid(station, ws.cookies.get(COOKIE)) or station.scene is None:
        await ws.close(code=4401, reason="no 3D-view session")
        return
    offered = list(ws.scope.get("subprotocols") or [])
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{station.scene.port}/",
            subprotocols=offered or None,
            max_size=None,
            compression=None,
        )
    except OSError:
        await ws.close(code=1011, reason="3D view unreachable")
        return
    await ws.accept(subprotocol=upstream.subprotocol)

    async def to_browser() -> None:
        async for msg in upstream:
            if isinstance(msg, bytes):
                await ws.send_bytes(msg)
            else:
                await ws.send_text(msg)

    async def to_viser() -> None:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    tasks = [asyncio.create_task(to_browser()), asyncio.create_task(to_viser())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:  # either side closing ends both pumps; their errors say only that
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await ws.close()
