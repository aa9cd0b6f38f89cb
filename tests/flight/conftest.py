"""Shared fixtures: a simulated PX4 on a free loopback port and a link to it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.link import LinkConfig, MavLink
from onboard_agent.flight.telemetry import Telemetry
from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig

SCALE = 5.0  # sim and agent share this clock: 5x faster than real time


@pytest.fixture
def clock() -> ScaledClock:
    return ScaledClock(SCALE)


@pytest.fixture
def vehicle(clock: ScaledClock) -> Iterator[SimVehicle]:
    v = SimVehicle(SimVehicleConfig(listen_port=0), clock).start()
    yield v
    v.close()


@pytest.fixture
def link(vehicle: SimVehicle, clock: ScaledClock) -> Iterator[tuple[MavLink, Telemetry]]:
    lk = MavLink(LinkConfig(connection=f"udpout:127.0.0.1:{vehicle.port}",
                            command_timeout_s=0.5), clock)
    tel = Telemetry(lk)
    lk.start()
    assert lk.wait_up(5.0), "no heartbeat from the simulated PX4"
    yield lk, tel
    lk.close()
