"""The flight stack assembled: link + telemetry + flow output + offboard + avoidance + failsafes.

:class:`FlightStack` is what the agent runtime and ``batmobility mission run`` hold. After
``start()`` it requests PX4's telemetry rates (:data:`TELEMETRY_RATES_HZ`, via
MAV_CMD_SET_MESSAGE_INTERVAL), reads the position hold's gains (:attr:`FlightStack.tuning`:
MPC_XY_P, MPC_XY_VEL_P_ACC) and runs the flow keep-alive; the runtime then calls
``stack.flow.send(...)`` per downward update and ``stack.avoidance.update(...)`` per forward
update; ``stack.executor(mission)`` builds a :class:`MissionExecutor`. Switching to real PX4
is ``LinkConfig.connection`` (``udpin:0.0.0.0:14540`` for SITL, ``/dev/ttyTHS1`` for TELEM2).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from typing import Any

from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.flight.avoidance import Avoidance, AvoidanceConfig
from onboard_agent.flight.clock import Clock
from onboard_agent.flight.executor import HoldTuning, MissionEvent, MissionExecutor
from onboard_agent.flight.failsafe import FailsafeConfig, Failsafes
from onboard_agent.flight.flow import FlowLimits, FlowMount, FlowSender
from onboard_agent.flight.link import CommandResult, LinkConfig, MavLink
from onboard_agent.flight.mission import Mission
from onboard_agent.flight.obstacle_map import Pose2D
from onboard_agent.flight.offboard import Offboard, SetpointLimits
from onboard_agent.flight.params import ParamClient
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
MEMORY_MIN_ALTITUDE_M = 0.5  # m above the ground
# PX4's own ranges for the position hold's gains (parameter metadata), 1/s
TUNING_RANGES = {"MPC_XY_P": (0.0, 2.0), "MPC_XY_VEL_P_ACC": (1.2, 5.0)}

log = logging.getLogger(__name__)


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
        connect: Callable[[LinkConfig], Any] | None = None,
    ) -> None:
        self.link = MavLink(link_config, clock, connect)
        self.clock = self.link.clock
        self.telemetry = Telemetry(self.link)
        self.flow = FlowSender(self.link, flow_rate_hz, mount, flow_limits)
        self.flow.on_range = self.telemetry.observe_range
        self.offboard = Offboard(self.link, self.telemetry, setpoint_limits)
        self.avoidance = Avoidance(avoidance, self.clock, pose=self._pose)
        self.failsafes = Failsafes(self.link, self.telemetry, self.flow, gs_last_seen, failsafe)
        self.params = ParamClient(self.link)
        self.tuning = HoldTuning()  # PX4's defaults until read from the vehicle
        self.rate_results: dict[int, CommandResult] = {}
        self._rates_done = threading.Event()
        self._rates = Background("px4-rates", self._request_rates, clock=self.clock)
        self.link.on_link_change(self._on_link)

    def _pose(self) -> Pose2D | None:
        """PX4's estimated (north, east, yaw) for the avoidance memory, if its local position
        is fresh and the vehicle is above :data:`MEMORY_MIN_ALTITUDE_M` (lower, the forward
        radar sees the floor, which is not an obstacle)."""
        s = self.telemetry.state
        if not self.telemetry.position_fresh() or s.height_m < MEMORY_MIN_ALTITUDE_M:
            return None
        return (s.x, s.y, s.yaw)

    def start(self, wait_link_s: float = 10.0) -> FlightStack:
        """Open the link, start the flow keep-alive and wait up to ``wait_link_s`` for PX4.

        Telemetry rates are requested every time the PX4 link comes up (also after a PX4
        reboot); :attr:`rate_results` holds the last answers.
        """
        self.link.start()
        self.flow.start_keepalive()
        if self.link.wait_up(wait_link_s):
            self.clock.wait(self._rates_done, 5.0)
        return self

    def _on_link(self, up: bool) -> None:
        # called on the link's I/O thread, which must keep reading for the ACKs to arrive
        if up:
            self._rates_done.clear()
            # a one-shot per link-up: forget a previous one without waiting for it (its ACKs
            # arrive on this very thread)
            self._rates.stop(timeout_s=0.0)
            self._rates.start()

    def _request_rates(self) -> None:
        for msg_id, hz in TELEMETRY_RATES_HZ.items():
            self.rate_results[msg_id] = self.link.set_message_interval(msg_id, hz)
        self.tuning = self._read_tuning()
        self._rates_done.set()

    def _read_tuning(self) -> HoldTuning:
        """The position hold's gains from PX4's MPC_XY_P and MPC_XY_VEL_P_ACC; PX4's
        defaults for any that does not answer or lies outside PX4's own range."""
        got: dict[str, float] = {}
        for name, (lo, hi) in TUNING_RANGES.items():
            try:
                value = self.params.read(name, timeout_s=1.0, retries=2)
            except UserError:
                log.warning("PX4 did not answer %s: the position hold uses PX4's default", name)
                continue
            if math.isfinite(value) and lo <= value <= hi and value > 0:
                got[name] = value
            else:
                log.warning("PX4's %s = %r is outside [%g, %g]: the position hold uses PX4's "
                            "default", name, value, lo, hi)
        d = HoldTuning()
        return HoldTuning(got.get("MPC_XY_P", d.position_gain),
                          1.0 / got["MPC_XY_VEL_P_ACC"] if "MPC_XY_VEL_P_ACC" in got
                          else d.brake_tau_s)

    def executor(
        self, mission: Mission, on_event: Callable[[MissionEvent], None] | None = None,
        on_state: Callable[[str], None] | None = None,
    ) -> MissionExecutor:
        return MissionExecutor(mission, self.offboard, self.telemetry, self.avoidance,
                               self.failsafes, on_event, on_state=on_state,
                               tuning=lambda: self.tuning)

    def close(self) -> None:
        self.offboard.stop_stream()
        self.flow.stop()
        self.link.close()

    def __enter__(self) -> FlightStack:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
