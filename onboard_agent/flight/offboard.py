"""Offboard velocity control of PX4: setpoint stream, arm, take off, hold, land, disarm.

Setpoints are body-frame velocities + yaw rate (:class:`Setpoint`: ``vx`` forward, ``vy``
right, ``vz`` down, m/s; ``yaw_rate`` rad/s, positive = clockwise seen from above), sent as
SET_POSITION_TARGET_LOCAL_NED with MAV_FRAME_BODY_NED (8) and type_mask 1479 (velocity +
yaw rate) at ``rate_hz`` (>= 10 Hz) by a stream thread, before and during OFFBOARD. PX4
rotates them by its yaw estimate. A setpoint that is not finite or breaks
:class:`SetpointLimits` raises :class:`~onboard_agent.errors.UserError` and is not sent; the
previous one stays. An optional ``guard`` (the avoidance safety gate) rewrites every setpoint
just before it is sent. The stream pauses while the PX4 link is down (nothing is commanded to
a vehicle we cannot hear).

Mode changes and arming are verified by PX4's HEARTBEAT, not assumed from the ACK.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.flight.link import CommandFailed, CommandResult, MavLink
from onboard_agent.flight.telemetry import Telemetry, VehicleState


class SetpointLimits(BaseModel):
    """Hard limits on any velocity setpoint sent to PX4."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    max_horizontal_m_s: float = Field(default=2.0, gt=0, le=10, description="|vx, vy|, m/s")
    max_vertical_m_s: float = Field(default=1.0, gt=0, le=5, description="|vz|, m/s")
    max_yaw_rate_deg_s: float = Field(default=90.0, gt=0, le=360, description="|yaw rate|")


@dataclass(frozen=True)
class Setpoint:
    """Body-frame velocity (m/s; vz down) and yaw rate (rad/s, clockwise from above)."""

    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate: float = 0.0

    def check(self, limits: SetpointLimits) -> Setpoint:
        """Return self, or raise UserError naming the bad field, value and limit."""
        for name in ("vx", "vy", "vz", "yaw_rate"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise UserError(f"setpoint.{name}: {v!r} is not a finite number")
        h = math.hypot(self.vx, self.vy)
        if h > limits.max_horizontal_m_s + 1e-9:
            raise UserError(
                f"setpoint.vx/vy: horizontal speed {h:.3g} m/s exceeds the limit "
                f"{limits.max_horizontal_m_s:g} m/s"
            )
        if abs(self.vz) > limits.max_vertical_m_s + 1e-9:
            raise UserError(
                f"setpoint.vz: {self.vz:.3g} m/s exceeds the limit {limits.max_vertical_m_s:g} m/s"
            )
        rate = math.degrees(abs(self.yaw_rate))
        if rate > limits.max_yaw_rate_deg_s + 1e-9:
            raise UserError(
                f"setpoint.yaw_rate: {rate:.3g} deg/s exceeds the limit "
                f"{limits.max_yaw_rate_deg_s:g} deg/s"
            )
        return self


HOVER = Setpoint()
# Final descent (m/s) below 0.5 m. PX4's land detector sees a commanded descent only while the
# velocity setpoint exceeds 1.1 x LNDMC_Z_VEL_MAX (0.25 m/s by default): slower, it never calls
# the touchdown. Faster winds PX4's thrust integrator down sooner on the floor: at 0.5 m/s PX4
# calls "landed" about 4 s after touchdown (1 s of wind-down, then 3 x 1 s with the radar
# blind), inside the 5 s EKF2_NOAID_TOUT that starts when the radar goes blind at 0.2 m.
TOUCHDOWN_M_S = 0.5


class Offboard:
    """Streams setpoints and runs the arm / take-off / land sequences."""

    def __init__(
        self,
        link: MavLink,
        telemetry: Telemetry,
        limits: SetpointLimits | None = None,
        rate_hz: float = 20.0,
    ) -> None:
        if not 10.0 <= rate_hz <= 100.0:
            raise ValueError(f"setpoint rate {rate_hz!r} Hz: must be within [10, 100]")
        self.link = link
        self.tel = telemetry
        self.clock = link.clock
        self.limits = limits or SetpointLimits()
        self.rate_hz = rate_hz
        self.guard: Callable[[Setpoint], Setpoint] | None = None
        self._sp = HOVER
        self.last_sent: Setpoint | None = None
        self.sent = 0
        self._stream_since = math.inf
        self._stream = Background("setpoints", self._run, clock=self.clock)
        self._stop = self._stream.stopping

    # ---- stream -------------------------------------------------------------------------
    def set(self, sp: Setpoint) -> None:
        """Make ``sp`` the streamed setpoint (validated first; invalid -> UserError)."""
        self._sp = sp.check(self.limits)

    @property
    def setpoint(self) -> Setpoint:
        return self._sp

    def start_stream(self) -> None:
        if not self._stream.running:
            self._stream_since = self.clock.now()
            self._stream.start()

    def stop_stream(self) -> None:
        """Stop commanding (PX4 falls back per COM_OBL_RC_ACT after COM_OF_LOSS_T)."""
        self._stream.stop()
        self._stream_since = math.inf

    @property
    def streaming(self) -> bool:
        return self._stream.running

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while not self.clock.wait(self._stop, period):
            if not self.link.up:
                continue
            sp = self._sp
            if self.guard is not None:
                sp = self.guard(sp)
            self.link.send(
                self.link.encoder.set_position_target_local_ned_encode(
                    int(self.clock.now() * 1000) & 0xFFFFFFFF,
                    self.link.target_system,
                    self.link.target_component,
                    px4.FRAME_BODY_NED,
                    px4.TYPEMASK_VELOCITY_YAW_RATE,
                    0.0, 0.0, 0.0,
                    sp.vx, sp.vy, sp.vz,
                    0.0, 0.0, 0.0,
                    0.0, sp.yaw_rate,
                )
            )
            self.last_sent = sp
            self.sent += 1

    # ---- sequences ----------------------------------------------------------------------
    def _wait(self, pred: Callable[[VehicleState], bool], timeout_s: float, what: str,
              res: CommandResult) -> None:
        if not self.tel.wait_for(pred, timeout_s):
            raise CommandFailed(what, res, f"not confirmed by PX4 heartbeat within {timeout_s:g} s")

    def enter_offboard(self, warmup_s: float = 1.5, timeout_s: float = 3.0) -> None:
        """Stream >= ``warmup_s``, DO_SET_MODE(OFFBOARD), then wait for main mode 6."""
        self.start_stream()
        self.clock.sleep(max(0.0, self._stream_since + warmup_s - self.clock.now()))
        res = self.link.command(
            px4.CMD_DO_SET_MODE,
            (px4.MODE_FLAG_CUSTOM, px4.MAIN_OFFBOARD, 0),
            what="set mode OFFBOARD",
            check=True,
        )
        self._wait(lambda s: s.main_mode == px4.MAIN_OFFBOARD, timeout_s, "set mode OFFBOARD", res)

    def arm(self, timeout_s: float = 3.0) -> None:
        res = self.link.command(px4.CMD_COMPONENT_ARM_DISARM, (1, 0), what="arm", check=True)
        self._wait(lambda s: s.armed, timeout_s, "arm", res)

    def disarm(self, force: bool = False, timeout_s: float = 3.0) -> None:
        p2 = px4.FORCE_DISARM_MAGIC if force else 0
        res = self.link.command(px4.CMD_COMPONENT_ARM_DISARM, (0, p2), what="disarm", check=True)
        self._wait(lambda s: not s.armed, timeout_s, "disarm", res)

    def hold(self) -> None:
        self.set(HOVER)

    def _period_tick(self) -> bool:
        self.clock.sleep(1.0 / self.rate_hz)
        return True

    def takeoff(self, height_m: float, climb_m_s: float = 0.5, timeout_s: float = 60.0,
                tick: Callable[[], bool] | None = None, tolerance_m: float = 0.05) -> None:
        """Climb (vz < 0, easing in over the last metre) until the height above the ground
        (:attr:`VehicleState.height_m`) reaches ``height_m``; hover.

        ``tick()`` waits one control period and returns False while the climb should hold
        (the executor's pause/failsafe hook); by default it only sleeps.
        """
        tick = tick or self._period_tick
        end = self.clock.now() + timeout_s
        while True:
            if self.clock.now() > end:
                self.hold()
                raise UserError(f"takeoff: {height_m:g} m not reached within {timeout_s:g} s "
                                f"(at {self.tel.state.height_m:.2f} m)")
            if not tick():
                continue
            err = height_m - self.tel.state.height_m
            if err <= tolerance_m:
                break
            self.set(Setpoint(vz=-min(climb_m_s, max(0.15, err))))
        self.hold()

    def land(self, descend_m_s: float = 0.5, timeout_s: float = 60.0,
             tick: Callable[[], object] | None = None) -> None:
        """Descend (vz > 0; below 0.5 m at max(:data:`TOUCHDOWN_M_S`, 0.6 x ``descend_m_s``))
        until PX4 reports on ground and disarmed (its land detector, then COM_DISARM_LAND)."""
        tick = tick or self._period_tick
        end = self.clock.now() + timeout_s
        while not (self.tel.state.landed and not self.tel.state.armed):
            if self.clock.now() > end:
                raise UserError(f"land: not confirmed by PX4 within {timeout_s:g} s "
                                f"({self.tel.state.mode_name}, {self.tel.state.height_m:.2f} m)")
            tick()
            slow = self.tel.state.height_m <= 0.5
            self.set(Setpoint(vz=max(TOUCHDOWN_M_S, 0.6 * descend_m_s) if slow else descend_m_s))
        self.hold()

    def land_px4(self) -> CommandResult:
        """Hand landing to PX4 (MAV_CMD_NAV_LAND -> AUTO.LAND); used by aborts and failsafes."""
        return self.link.command(px4.CMD_NAV_LAND, (), what="land")
