"""Fan-out of vehicle telemetry to browsers through per-client bounded queues.

Everything here runs on the server's asyncio loop. :meth:`TelemetryHub.publish` never awaits:
each browser has its own queue of ``maxsize`` frames and, when it is full, the OLDEST frame is
dropped and counted for that browser alone. A slow or frozen tab therefore loses frames but
never slows the agent connection or the other browsers; the per-connection sender task is the
only thing that waits on a socket.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

Frame = str | bytes
"""A WebSocket frame as sent: JSON text or a binary heatmap."""


@dataclass(eq=False)
class Subscriber:
    """One browser connection's queue and its drop counter."""

    vehicle_id: str
    queue: asyncio.Queue[Frame]
    dropped: int = 0
    sent: int = 0


@dataclass
class TelemetryHub:
    maxsize: int = 256
    _subs: dict[str, set[Subscriber]] = field(default_factory=dict)

    def subscribe(self, vehicle_id: str) -> Subscriber:
        sub = Subscriber(vehicle_id, asyncio.Queue(self.maxsize))
        self._subs.setdefault(vehicle_id, set()).add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        subs = self._subs.get(sub.vehicle_id)
        if subs is not None:
            subs.discard(sub)
            if not subs:
                del self._subs[sub.vehicle_id]

    def publish(self, vehicle_id: str, frame: Frame) -> None:
        """Queue ``frame`` for every browser watching ``vehicle_id``; never blocks."""
        for sub in self._subs.get(vehicle_id, ()):
            push(sub, frame)

    def subscribers(self, vehicle_id: str) -> int:
        return len(self._subs.get(vehicle_id, ()))

    def dropped(self, vehicle_id: str) -> int:
        return sum(s.dropped for s in self._subs.get(vehicle_id, ()))


def push(sub: Subscriber, frame: Frame) -> None:
    """Put ``frame`` on one subscriber's queue, dropping its oldest frame when full."""
    if sub.queue.full():
        sub.queue.get_nowait()
        sub.dropped += 1
    sub.queue.put_nowait(frame)
