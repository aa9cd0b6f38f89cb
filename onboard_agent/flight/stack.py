"""The flight stack assembled: link + telemetry + flow output + offboard + avoidance + failsafes.

:class:`FlightStack` is what the agent runtime and ``batmobility mission run`` hold. After
``start()`` it requests PX4's telemetry rates (:data:`TELEMETRY_RATES_HZ`, via
MAV_CMD_SET_MESSAGE_INTERVAL) and runs the flow keep-alive; the runtime then calls
``stack.flow.send(...)`` per downward update and ``stack.avoidance.update(...)`` per forward
update; ``stack.executor(mission)`` builds a :class:`MissionExecutor`. Switching to real PX4
is ``LinkConfig.connection`` (``udpin:0.0.0.0:14540`` for SITL, ``/dev/ttyTHS1`` for TELEM2).
"""

from __future__ import annotations

from collections.abc import Callable

from onboard_agent.flight.avoidance import Avoidance, AvoidanceConfig
from onboard_agent.flight.clock import Clock
from onboard_agent.flight.executor import MissionEvent, MissionExecutor
from onboard_agent.flight.failsafe import FailsafeConfig, Failsafes
from onboard_agent.flight.flow import FlowLimits, FlowMount, FlowSender
from onboard_agent.flight.link import CommandResult, LinkConfig, MavLink
from onboard_agent.flight.mission import Mission
from onboard_agent.flight.offboard import Offboard, SetpointLimits
from onboard_agent.flight.telemetry import Telemetry

# message id -> rate we ask PX4 for on the companion link (Hz)
TELEMETRY_RATES_HZ: dict[int, float] = {
    30: 20.0,  # ATTITUDE
    32: 30.0,  # LOCAL_POSITION_NED
    230: 5.0,  # ESTIMATOR_STATUS (PX4 default 1 Hz; aiding changes must show quickly)
    245: 5.0,  # EXTENDED_SYS_STATE
    1: 2.0,  # SYS_STATUS
    147: 1.0,  # BATTERY_STATUS
}


class FlightStack:
    """Everything between the radar estimates and PX4, over one MAVLink link."""

    def __init__(
        self,
        link_config: LinkConfig,
        flow_rate_hz: float,
        clock: Clock | None = None,
        mount: FlowMount | None = None,
        flow_limits: FlowLimits | None = None,
        setpoint_limits: SetpointLimits | None = None,
        avoidance: AvoidanceConfig | None = None,
        failsafe: FailsafeConfig | None = None,
        gs_last_seen: Callable[[], float] | None = None,
    ) -> None:
        self.link = MavLink(link_config, clock)
        self.clock = self.link.clock
        self.telemetry = Telemetry(self.link)
        self.flow = FlowSender(self.link, flow_rate_hz, mount, flow_limits)
        self.offboard = Offboard(self.link, self.telemetry, setpoint_limits)
        self.avoidance = Avoidance(avoidance, self.clock)
        self.failsafes = Failsafes(self.link, self.telemetry, self.flow, gs_last_seen, failsafe)
        self.rate_results: dict[int, CommandResult] = {}

    def start(self, wait_link_s: float = 10.0) -> FlightStack:
        """Open the link, start the flow keep-alive, wait for PX4 and request telemetry rates."""
        self.link.start()
        self.flow.start_keepalive()
        if self.link.wait_up(wait_link_s):
            for msg_id, hz in TELEMETRY_RATES_HZ.items():
                self.rate_results[msg_id] = self.link.set_message_interval(msg_id, hz)
        return self

    def executor(
        self, mission: Mission, on_event: Callable[[MissionEvent], None] | None = None
    ) -> MissionExecutor:
        return MissionExecutor(mission, self.offboard, self.telemetry, self.avoidance,
                               self.failsafes, on_event)

    def close(self) -> None:
        self.offboard.stop_stream()
        self.flow.stop()
        self.link.close()

    def __enter__(self) -> FlightStack:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
