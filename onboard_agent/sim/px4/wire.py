"""An in-memory MAVLink link between the simulated PX4 and the flight stack.

:class:`MemoryWire` carries the same MAVLink 2 bytes as the UDP link (each write is one
datagram, delivered whole and in order) without a socket, so that a flight on a
:class:`~onboard_agent.flight.clock.LockstepClock` sees a message the moment it was sent (a
loopback socket hands it over when the kernel gets to it). The vehicle end is
``SimVehicle(wire=...)``; the flight stack's end is a pymavlink connection,
``FlightStack(connect=wire.connection)``. Readers wait on the wire through the clock.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

from pymavlink import mavutil

from onboard_agent.flight.clock import Clock
from onboard_agent.flight.link import LinkConfig


class _Direction:
    def __init__(self) -> None:
        self.datagrams: deque[bytes] = deque()
        self.ready = threading.Event()

    def put(self, data: bytes) -> None:
        self.datagrams.append(bytes(data))
        self.ready.set()

    def take(self) -> bytes | None:
        if self.datagrams:
            return self.datagrams.popleft()
        self.ready.clear()
        if self.datagrams:  # written between the check and the clear
            self.ready.set()
        return None


class MemoryWire:
    """Both directions of one link (module doc); ``clock`` is the flight's clock."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.to_vehicle = _Direction()
        self.to_agent = _Direction()

    def connection(self, config: LinkConfig) -> WireConnection:
        """The flight stack's end, as ``MavLink``'s ``connect`` hook."""
        return WireConnection(self, config.source_system, config.source_component)


class WireConnection(mavutil.mavfile):
    """A pymavlink connection on the flight stack's end of a :class:`MemoryWire`."""

    def __init__(self, wire: MemoryWire, source_system: int, source_component: int) -> None:
        self.wire = wire
        super().__init__(None, "memory", source_system=source_system,
                         source_component=source_component, input=False)

    def recv(self, n: int | None = None) -> bytes:
        return self.wire.to_agent.take() or b""

    def write(self, buf: Any) -> None:
        self.wire.to_vehicle.put(bytes(buf))

    def select(self, timeout: float) -> bool:
        return self.wire.clock.wait(self.wire.to_agent.ready, timeout)

    def close(self) -> None:
        """Nothing to release (the wire lives as long as its flight)."""
