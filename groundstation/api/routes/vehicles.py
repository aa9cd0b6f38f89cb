"""Vehicles: list, state, land, and the live telemetry stream for browsers."""

from __future__ import annotations

import asyncio
import json
import re
import time
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketException, status

from groundstation.api.deps import (
    AUTH_RESPONSES,
    COMMAND_RESPONSES,
    OperatorDep,
    StationDep,
    VehicleId,
    ViewerDep,
    browser_role,
    relay,
)
from groundstation.api.ws import send_frame, until_disconnect, until_first
from groundstation.hub import Subscriber, push
from groundstation.security import Role
from groundstation.station import Station
from groundstation.vehicles import VehicleUnavailableError
from onboard_agent.protocol import NAME_PATTERN, Ack, Land

router = APIRouter(prefix="/api/vehicles", tags=["vehicles"], responses=AUTH_RESPONSES)
STATS_PERIOD_S = 1.0


@router.get("")
def list_vehicles(_: ViewerDep, station: StationDep) -> list[dict[str, Any]]:
    """Every vehicle connected, or seen within ``vehicle_expiry_s``."""
    sessions = station.vehicles.current()
    return [station.vehicle_summary(sessions[vid]) for vid in sorted(sessions)]


@router.get("/{vehicle_id}", responses={404: {"description": "unknown vehicle"}})
def show_vehicle(_: ViewerDep, station: StationDep, vehicle_id: str = VehicleId) -> dict[str, Any]:
    """Summary plus the latest message of each telemetry type and the recent events."""
    try:
        session = station.vehicles.get(vehicle_id)
    except VehicleUnavailableError as exc:
        raise HTTPException(exc.status, str(exc)) from None
    latest = {k: m.model_dump(mode="json") for k, m in session.latest.items() if k != "event"}
    events = [e.model_dump(mode="json") for e in session.events]
    return {**station.vehicle_summary(session), "latest": latest, "events": events}


@router.post("/{vehicle_id}/land", responses=COMMAND_RESPONSES)
async def land(_: OperatorDep, station: StationDep, vehicle_id: str = VehicleId) -> Ack:
    """Land now (the agent aborts any mission first)."""
    return await relay(station, vehicle_id, Land())


@router.websocket("/{vehicle_id}/stream")
async def stream(ws: WebSocket, vehicle_id: str) -> None:
    """Live telemetry for one vehicle: the agent's frames unchanged plus station messages.

    Authenticate with the WebSocket subprotocols ``["bearer", <viewer or operator token>]``;
    the server answers with subprotocol ``bearer``. At most ``streams_per_token`` streams are
    open per token at once; each has its own bounded drop-oldest queue (``hub.py``). The
    token, not a cookie, authenticates, so a foreign page cannot ride on it (no Origin check
    needed).
    """
    station: Station = ws.app.state.station
    role = browser_role(station, ws)
    if role is None or role < Role.VIEWER:
        raise WebSocketException(status.WS_1008_POLICY_VIOLATION, "viewer token required")
    if not _valid_id(vehicle_id):
        raise WebSocketException(status.WS_1008_POLICY_VIOLATION, "bad vehicle id")
    cap = station.settings.streams_per_token
    if station.streams[role] >= cap:
        raise WebSocketException(
            status.WS_1008_POLICY_VIOLATION, f"this token already has {cap} streams open"
        )
    station.streams[role] += 1
    try:
        await ws.accept(subprotocol="bearer")
        sub = station.hub.subscribe(vehicle_id)
        try:
            for frame in station.snapshot(vehicle_id):
                push(sub, frame)
            await until_first(_send(ws, sub), _stats(sub), until_disconnect(ws))
        finally:
            station.hub.unsubscribe(sub)
    finally:
        station.streams[role] -= 1


def _valid_id(vehicle_id: str) -> bool:
    return re.fullmatch(NAME_PATTERN, vehicle_id) is not None


async def _send(ws: WebSocket, sub: Subscriber) -> None:
    while True:
        await send_frame(ws, await sub.queue.get())
        sub.sent += 1


async def _stats(sub: Subscriber) -> None:
    """Once a second, tell the browser how many frames it has lost (its own counter)."""
    while True:
        await asyncio.sleep(STATS_PERIOD_S)
        push(
            sub,
            json.dumps(
                {
                    "type": "client",
                    "t": time.time(),
                    "dropped": sub.dropped,
                    "sent": sub.sent,
                    "queued": sub.queue.qsize(),
                }
            ),
        )
