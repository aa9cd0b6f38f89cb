"""Fly a mission end to end against the simulated PX4 over loopback UDP.

:func:`run_sim_mission` starts a :class:`~onboard_agent.sim.vehicle.SimVehicle` on a free
127.0.0.1 port, a :class:`~onboard_agent.flight.stack.FlightStack` connected to it with
``udpout:``, IDEAL flow (and, with ``walls``, IDEAL obstacles) from the simulator's ground
truth, and runs the :class:`~onboard_agent.flight.executor.MissionExecutor`. The same code
paths as a real flight are used everywhere except the ideal radar stand-ins.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.flight.executor import MissionEvent
from onboard_agent.flight.link import LinkConfig
from onboard_agent.flight.mission import Mission
from onboard_agent.flight.offboard import SetpointLimits
from onboard_agent.flight.stack import FlightStack
from onboard_agent.sim.vehicle import SimVehicle, SimVehicleConfig, TrueState
from onboard_agent.sim.vehicle_ideal import IdealFlowFeeder, IdealObstacles, Wall, ray_distance


@dataclass
class SimRunResult:
    """Outcome of one simulated mission."""

    state: str
    events: list[MissionEvent]
    track: list[TrueState] = field(default_factory=list)  # truth at ~10 Hz
    flow_sent: int = 0
    setpoints_sent: int = 0
    max_altitude_m: float = 0.0
    min_wall_distance_m: float = math.inf


def run_sim_mission(
    mission: Mission,
    flow_rate_hz: float,
    clock: Clock | None = None,
    walls: list[Wall] | None = None,
    on_event: Callable[[MissionEvent], None] | None = None,
    timeout_s: float = 900.0,
) -> SimRunResult:
    """Run ``mission`` against a fresh simulated PX4; returns the final state and the track."""
    clock = clock or WallClock()
    vehicle = SimVehicle(SimVehicleConfig(listen_port=0), clock).start()
    lim = mission.limits
    stack = FlightStack(
        LinkConfig(connection=f"udpout:127.0.0.1:{vehicle.port}"),
        flow_rate_hz,
        clock,
        setpoint_limits=SetpointLimits(
            max_horizontal_m_s=lim.max_speed_m_s, max_vertical_m_s=lim.max_vertical_m_s,
            max_yaw_rate_deg_s=lim.max_yaw_rate_deg_s),
    )
    result = SimRunResult(state="idle", events=[])
    last_track = [-math.inf]

    def record(tr: TrueState) -> None:
        result.max_altitude_m = max(result.max_altitude_m, tr.altitude_m)
        if tr.t - last_track[0] >= 0.1:
            last_track[0] = tr.t
            result.track.append(tr)

    vehicle.on_step(record)
    feeder = IdealFlowFeeder(vehicle, stack.flow, flow_rate_hz)
    # avoidance is always live: no walls means ideal p = 0 (an unknown scene blocks forward)
    obstacles = IdealObstacles(vehicle, walls or [], stack.avoidance.update, flow_rate_hz)
    try:
        stack.link.start()
        feeder.start()  # flow flows before we ask anything, like on a real vehicle
        obstacles.start()
        stack.start()
        ex = stack.executor(mission, on_event)
        ex.start()
        result.state = ex.wait(timeout_s)
        result.events = list(ex.events)
    finally:
        obstacles.stop()
        feeder.stop()
        result.flow_sent = stack.flow.sent
        result.setpoints_sent = stack.offboard.sent
        stack.close()
        vehicle.close()
    if walls:
        result.min_wall_distance_m = min(
            (min(ray_distance((t.position[0], t.position[1]), math.radians(a), walls)
                 for a in range(0, 360, 5)) for t in result.track), default=math.inf)
    return result
