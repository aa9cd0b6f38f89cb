"""Connected vehicles: the latest telemetry of each, and command relay with acknowledgements.

A vehicle is known by the ``vehicle_id`` of its hello. A second connection with the same id
(an agent that restarted before the old socket timed out) replaces the first, whose pending
commands fail with "vehicle reconnected" (only a hello with that vehicle's own key gets this
far, see ``api/routes/agent.py``). State is kept after a disconnect so the dashboard and REST
can still show the last values, marked ``connected = false``, for ``expiry_s`` seconds after
the vehicle was last heard; then it is forgotten.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from onboard_agent.heatmap_frame import HeatmapKind
from onboard_agent.protocol import Ack, Command, Event, Hello, Pose, Telemetry, encode

OUTBOX_SIZE = 64
"""Commands waiting to be written to one agent socket."""


class VehicleUnavailableError(Exception):
    """The command cannot reach the vehicle (unknown id, disconnected, link congested)."""

    def __init__(self, vehicle_id: str, reason: str, status: int) -> None:
        super().__init__(f"vehicle {vehicle_id!r}: {reason}")
        self.status = status


class CommandTimeoutError(Exception):
    """The vehicle did not acknowledge in time."""


@dataclass(eq=False)
class VehicleSession:
    """One agent connection and everything it has told us."""

    hello: Hello
    connected_at: float = field(default_factory=time.time)
    last_seen: float = field(default_factory=time.time)
    connected: bool = True
    outbox: asyncio.Queue[str] = field(default_factory=lambda: asyncio.Queue(OUTBOX_SIZE))
    kicked: asyncio.Event = field(default_factory=asyncio.Event)
    latest: dict[str, Telemetry] = field(default_factory=dict)
    latest_text: dict[str, str] = field(default_factory=dict)
    heatmaps: dict[HeatmapKind, bytes] = field(default_factory=dict)
    events: deque[Event] = field(default_factory=lambda: deque(maxlen=200))
    pending: dict[str, asyncio.Future[Ack]] = field(default_factory=dict)
    received: int = 0
    malformed: int = 0
    mission: dict[str, Any] | None = None
    mission_id: str | None = None

    @property
    def vehicle_id(self) -> str:
        return self.hello.vehicle_id

    def remember(self, msg: Telemetry, text: str) -> None:
        """Keep the newest message of each type (poses per source) and the event log."""
        key = f"pose:{msg.source}" if isinstance(msg, Pose) else msg.type
        self.latest[key] = msg
        self.latest_text[key] = text
        if isinstance(msg, Event):
            self.events.append(msg)

    def fail_pending(self, reason: str) -> None:
        for fut in self.pending.values():
            if not fut.done():
                fut.set_exception(VehicleUnavailableError(self.vehicle_id, reason, 409))
        self.pending.clear()


@dataclass
class VehicleRegistry:
    expiry_s: float = 3600.0
    """A disconnected vehicle last heard longer ago than this is forgotten (s)."""
    sessions: dict[str, VehicleSession] = field(default_factory=dict)

    def expire(self) -> None:
        """Forget disconnected vehicles not heard from for ``expiry_s``."""
        cutoff = time.time() - self.expiry_s
        gone = [v for v, s in self.sessions.items() if not s.connected and s.last_seen < cutoff]
        for vid in gone:
            del self.sessions[vid]

    def current(self) -> dict[str, VehicleSession]:
        """The sessions still remembered (connected, or disconnected for under ``expiry_s``)."""
        self.expire()
        return self.sessions

    def attach(self, hello: Hello) -> VehicleSession:
        """Register a new connection, replacing (and kicking) an older one with the same id."""
        self.expire()
        old = self.sessions.get(hello.vehicle_id)
        if old is not None and old.connected:
            old.connected = False
            old.kicked.set()
            old.fail_pending("vehicle reconnected")
        session = VehicleSession(hello)
        if old is not None:
            session.mission, session.mission_id = old.mission, old.mission_id
        self.sessions[hello.vehicle_id] = session
        return session

    def detach(self, session: VehicleSession) -> None:
        session.connected = False
        session.last_seen = time.time()
        session.fail_pending("vehicle disconnected")

    def get(self, vehicle_id: str) -> VehicleSession:
        session = self.current().get(vehicle_id)
        if session is None:
            known = ", ".join(sorted(self.sessions)) or "none"
            raise VehicleUnavailableError(vehicle_id, f"unknown vehicle (known: {known})", 404)
        return session

    async def command(self, vehicle_id: str, cmd: Command, timeout_s: float) -> Ack:
        """Send one command and wait for its ack.

        Raises :class:`VehicleUnavailableError` when nothing could be sent and
        :class:`CommandTimeoutError` when no ack came within ``timeout_s``.
        """
        session = self.get(vehicle_id)
        if not session.connected:
            raise VehicleUnavailableError(vehicle_id, "not connected", 409)
        fut: asyncio.Future[Ack] = asyncio.get_running_loop().create_future()
        try:
            session.outbox.put_nowait(encode(cmd))
        except asyncio.QueueFull:
            raise VehicleUnavailableError(vehicle_id, "command link congested", 503) from None
        session.pending[cmd.id] = fut
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except TimeoutError:
            raise CommandTimeoutError(
                f"vehicle {vehicle_id!r}: no ack for {cmd.body.kind} within {timeout_s:g} s"
            ) from None
        finally:
            session.pending.pop(cmd.id, None)

    def resolve(self, session: VehicleSession, ack: Ack) -> bool:
        """Hand an ack to the waiting command; False for an id nobody waits for."""
        fut = session.pending.get(ack.id)
        if fut is None or fut.done():
            return False
        fut.set_result(ack)
        return True
