"""Fly a mission end to end against the simulated PX4 over loopback UDP.

:class:`SimRun` starts a :class:`~onboard_agent.sim.px4.vehicle.SimVehicle` on a free 127.0.0.1
port, a :class:`~onboard_agent.flight.stack.FlightStack` connected to it with ``udpout:``,
IDEAL flow and IDEAL obstacles (walls, or open space) from the simulator's ground truth, and
runs the :class:`~onboard_agent.flight.executor.MissionExecutor`. Everything except the ideal
radar stand-ins is the code that flies a real vehicle. Tests reach ``run.vehicle``,
``run.stack`` and ``run.feeder`` from ``on_event`` to inject faults.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.flight.executor import MissionEvent, MissionExecutor
from onboard_agent.flight.failsafe import FailsafeConfig
from onboard_agent.flight.link import LinkConfig
from onboard_agent.flight.mission import Mission
from onboard_agent.flight.offboard import SetpointLimits
from onboard_agent.flight.stack import FlightStack
from onboard_agent.sim.px4.ideal import IdealFlowFeeder, IdealObstacles, Wall, ray_distance
from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig, TrueState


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


class SimRun:
    """One mission against a fresh simulated PX4 (see module doc)."""

    def __init__(
        self,
        mission: Mission,
        flow_rate_hz: float,
        clock: Clock | None = None,
        walls: list[Wall] | None = None,
        gs_last_seen: Callable[[], float] | None = None,
        failsafe: FailsafeConfig | None = None,
        flow_bias_body_m_s: tuple[float, float] = (0.0, 0.0),
        drag_per_s: float = 0.0,
    ) -> None:
        """``drag_per_s``: the airframe's linear drag over its mass (1/s); 0 by default, an
        airframe that keeps its speed, SIH's is ``hil_truth.SIH_DRAG_PER_S``."""
        self.mission = mission
        self.clock = clock or WallClock()
        self.walls = walls or []
        self.vehicle = SimVehicle(SimVehicleConfig(listen_port=0, drag_per_s=drag_per_s),
                                  self.clock)
        lim = mission.limits
        self.stack = FlightStack(
            LinkConfig(connection="udpout:127.0.0.1:1"),  # port set in run()
            flow_rate_hz,
            self.clock,
            setpoint_limits=SetpointLimits(
                max_horizontal_m_s=lim.max_speed_m_s, max_vertical_m_s=lim.max_vertical_m_s,
                max_yaw_rate_deg_s=lim.max_yaw_rate_deg_s),
            failsafe=failsafe,
            gs_last_seen=gs_last_seen,
        )
        self.feeder = IdealFlowFeeder(self.vehicle, self.stack.flow, flow_rate_hz,
                                      bias_body_m_s=flow_bias_body_m_s)
        # avoidance is always live: open space gives ideal p = 0 (no input would block forward)
        self.obstacles = IdealObstacles(self.vehicle, self.walls, self.stack.avoidance.update,
                                        flow_rate_hz)
        self.executor: MissionExecutor | None = None

    def run(self, on_event: Callable[[MissionEvent], None] | None = None,
            timeout_s: float = 900.0, linger_s: float = 0.0) -> SimRunResult:
        """Fly; ``linger_s`` keeps the simulated PX4 running after the mission ends (s)."""
        result = SimRunResult(state="idle", events=[])
        last_track = [-math.inf]

        def record(tr: TrueState) -> None:
            result.max_altitude_m = max(result.max_altitude_m, tr.altitude_m)
            if tr.t - last_track[0] >= 0.1:
                last_track[0] = tr.t
                result.track.append(tr)

        self.vehicle.on_step(record)
        self.vehicle.start()
        self.stack.link.config = self.stack.link.config.model_copy(
            update={"connection": f"udpout:127.0.0.1:{self.vehicle.port}"})
        try:
            self.stack.link.start()
            self.feeder.start()  # flow flows before anything is asked, as on a real vehicle
            self.obstacles.start()
            self.stack.start()
            self.executor = self.stack.executor(self.mission, on_event)
            self.executor.start()
            result.state = self.executor.wait(timeout_s)
            result.events = list(self.executor.events)
            self.clock.sleep(linger_s)
        finally:
            self.obstacles.stop()
            self.feeder.stop()
            result.flow_sent = self.stack.flow.sent
            result.setpoints_sent = self.stack.offboard.sent
            self.stack.close()
            self.vehicle.close()
            result.track.append(self.vehicle.truth())  # the final state, after the last event
        if self.walls:
            result.min_wall_distance_m = min(
                (min(ray_distance((t.position[0], t.position[1]), math.radians(a), self.walls)
                     for a in range(0, 360, 5)) for t in result.track), default=math.inf)
        return result


def run_sim_mission(
    mission: Mission,
    flow_rate_hz: float,
    clock: Clock | None = None,
    walls: list[Wall] | None = None,
    on_event: Callable[[MissionEvent], None] | None = None,
    timeout_s: float = 900.0,
) -> SimRunResult:
    """Run ``mission`` against a fresh simulated PX4; returns the final state and the track."""
    return SimRun(mission, flow_rate_hz, clock, walls).run(on_event, timeout_s)
