"""The agent endpoint: vehicles connect here (protocol: onboard_agent.protocol).

The connection is accepted, then the first frame must be a valid hello with this protocol
version and the key enrolled for its ``vehicle_id`` (:mod:`groundstation.enrolment`) within
``hello_timeout_s``; otherwise a ``reject`` with the reason is sent and the socket closed with
code 1008 (policy violation). A refused hello never touches the connected vehicle of that id,
and nothing from an unauthenticated connection reaches the hub, a browser or a recording.
While connected, the key is checked again every ``KEY_RECHECK_S`` seconds, so revoking it
closes the connection.
"""

from __future__ import annotations

import asyncio
import logging
import time

from fastapi import APIRouter, WebSocket, status

from groundstation.api.ws import until_first
from groundstation.station import Station
from groundstation.vehicles import VehicleSession
from onboard_agent.protocol import (
    PROTOCOL_VERSION,
    Hello,
    ProtocolError,
    Reject,
    Welcome,
    encode,
    parse_agent_message,
)

router = APIRouter(tags=["agent"])
log = logging.getLogger(__name__)
KEY_RECHECK_S = 2.0


@router.websocket("/api/agent")
async def agent_link(ws: WebSocket) -> None:
    station: Station = ws.app.state.station
    await ws.accept()
    hello = await _hello(ws, station)
    if not isinstance(hello, Hello):
        if hello is not None:
            await _reject(ws, hello)
        return
    session = station.connect(hello)
    revoked = asyncio.Event()
    try:
        await ws.send_text(encode(Welcome(vehicle_id=hello.vehicle_id, server_time=time.time())))
        await until_first(
            _commands(ws, session),
            _telemetry(ws, station, session),
            session.kicked.wait(),
            _key_watch(station, hello, revoked),
        )
    finally:
        station.disconnect(session)
        if session.kicked.is_set():
            await ws.close(status.WS_1008_POLICY_VIOLATION, "replaced by a newer connection")
        elif revoked.is_set():
            log.warning("vehicle %s: key revoked, connection closed", hello.vehicle_id)
            await ws.close(status.WS_1008_POLICY_VIOLATION, "vehicle key revoked")


async def _hello(ws: WebSocket, station: Station) -> Hello | str | None:
    """The valid hello, the reason to reject the connection, or None if it went away."""
    try:
        first = await asyncio.wait_for(ws.receive(), station.settings.hello_timeout_s)
    except TimeoutError:
        return f"no hello within {station.settings.hello_timeout_s:g} s"
    if first["type"] == "websocket.disconnect":
        return None
    text = first.get("text")
    if text is None:
        return "the first message must be a JSON hello"
    try:
        msg = parse_agent_message(text)
    except ProtocolError as exc:
        return str(exc)
    if not isinstance(msg, Hello):
        return f"the first message must be 'hello', got {msg.type!r}"
    if msg.version != PROTOCOL_VERSION:
        return (
            f"protocol version {msg.version} not supported; this station speaks {PROTOCOL_VERSION}"
        )
    if not station.keys.check(msg.vehicle_id, msg.token):
        log.warning(
            "vehicle %s: hello with a key that is not its enrolled one (enrol or re-key it "
            "with `batmobility vehicles enrol %s`)",
            msg.vehicle_id,
            msg.vehicle_id,
        )
        return f"vehicle {msg.vehicle_id!r}: not enrolled here or wrong key"
    return msg


async def _key_watch(station: Station, hello: Hello, revoked: asyncio.Event) -> None:
    """Set ``revoked`` and return once the vehicle's key is no longer valid (revoked or
    re-keyed)."""
    while station.keys.check(hello.vehicle_id, hello.token):
        await asyncio.sleep(KEY_RECHECK_S)
    revoked.set()


async def _reject(ws: WebSocket, reason: str) -> None:
    log.warning("agent connection refused: %s", reason)
    await ws.send_text(encode(Reject(reason=reason[:500])))
    await ws.close(status.WS_1008_POLICY_VIOLATION, reason[:120])


async def _commands(ws: WebSocket, session: VehicleSession) -> None:
    while True:
        await ws.send_text(await session.outbox.get())


async def _telemetry(ws: WebSocket, station: Station, session: VehicleSession) -> None:
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return
        if msg.get("bytes") is not None:
            station.ingest_heatmap(session, msg["bytes"])
        elif msg.get("text") is not None:
            station.ingest_text(session, msg["text"])
