"""A simulated PX4 quadrotor: a MAVLink 2 peer on loopback UDP that behaves like PX4.

What it does (``../shared/reference/px4_mavlink.md`` 6.6 lists the behaviours copied):

- UDP like PX4 SITL's onboard link: binds ``127.0.0.1:listen_port`` (14580), sends to
  ``127.0.0.1:peer_port`` (14540) until a peer writes, then latches that peer.
- HEARTBEAT 1 Hz (sysid 1, compid 1, quadrotor, autopilot PX4, custom_mode main/sub,
  armed bit, system_status STANDBY/ACTIVE/CRITICAL); ATTITUDE, LOCAL_POSITION_NED,
  ESTIMATOR_STATUS, EXTENDED_SYS_STATE, SYS_STATUS, BATTERY_STATUS streams whose rates
  MAV_CMD_SET_MESSAGE_INTERVAL changes; STATUSTEXT on every rejection and failsafe.
- Commands with COMMAND_ACK: DO_SET_MODE/SET_MODE (armed: rejected unless the mode can run;
  LAND always), ARM_DISARM (preflight checks; force only for disarm; auto-disarm
  COM_DISARM_PRFLT + spool-up after arming without takeoff and COM_DISARM_LAND after
  landing), NAV_LAND, SET_MESSAGE_INTERVAL; target 0/other -> FAILED; unknown -> UNSUPPORTED.
  NAV_TAKEOFF is answered UNSUPPORTED (AUTO.TAKEOFF is not simulated; take off in offboard).
- OFFBOARD needs SET_POSITION_TARGET_LOCAL_NED (frame 1 or 8, velocity not ignored) newer
  than COM_OF_LOSS_T and a valid velocity estimate; when either is lost in the air it falls
  back to AUTO.LAND (COM_OBL_RC_ACT; Hold/Return need GPS, so every choice ends in Land).
- An estimator that fuses the OPTICAL_FLOW_RAD and DISTANCE_SENSOR it receives with EKF2's
  noise, gating and delay model, its height on a barometer whose origin is not the ground
  (:mod:`onboard_agent.sim.px4.estimator`). The controller flies the *estimate*, so
  biased or late flow makes the real vehicle drift. No fused flow for EKF2_NOAID_TOUT ->
  local position invalid -> in the air PX4's failsafe lands *blind* (level, no horizontal
  control: the vehicle keeps drifting with the velocity it had).
- PX4's land detector (ground contact -> maybe landed -> landed, 1 s, or 3 s while the range
  is invalid) on a PI vertical-velocity thrust loop (:mod:`onboard_agent.sim.px4.land`):
  on touchdown "in air" stays for seconds; EXTENDED_SYS_STATE, arming, disarming and
  COM_DISARM_LAND follow the detector, not the floor contact.
- Arming refused while a sensor that SYS_HAS_NUM_DIST / SYS_HAS_NUM_OF require has sent
  nothing for 1 s ("Preflight Fail: ... missing"), and while the estimate is invalid.
- PX4's smooth take-off: after COM_SPOOLUP_TIME, a climb command ramps the upward velocity
  limit from -g / MPC_Z_VEL_P_ACC to the commanded climb over MPC_TKO_RAMP_T (3 s), so the
  land detector says "in air" about 2.5 s before the vehicle leaves the ground.
- Quadrotor dynamics: PX4's horizontal velocity PID on the *estimate* (MPC_XY_VEL_P/I/D_ACC,
  limited to MPC_ACC_HOR), the thrust vector following the commanded acceleration with the
  attitude loop's time constant 1 / MC_ROLL_P (tilt from the achieved acceleration),
  first-order yaw rate, a flat floor at z = 0 (NED, z down), free fall when disarmed in air.
- PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET over the table in
  :mod:`onboard_agent.sim.px4.params`; behaviour reads those values.

Ground truth for the radar simulator: :meth:`SimVehicle.truth` returns a :class:`TrueState`
(NED position/velocity, attitude, altitude above ground, body velocity) and
:meth:`SimVehicle.on_step` registers a callback run after every physics step.
Time comes from a :class:`~onboard_agent.flight.clock.Clock`: a ``ScaledClock`` runs it
faster than real time in tests; the physics integrates the clock's elapsed time in
``1 / physics_hz`` steps.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field
from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.flight import px4
from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.flight.params import decode_param, encode_param
from onboard_agent.sim.px4.estimator import Attitude, Estimator
from onboard_agent.sim.px4.land import G, LandDetector, LandInputs, VerticalThrust
from onboard_agent.sim.px4.params import PX4_DEFAULTS

LOOPBACK = "127.0.0.1"
# message id -> default rate (Hz) on an onboard link; PX4's onboard defaults, thinned
DEFAULT_STREAMS: dict[int, float] = {
    30: 20.0,  # ATTITUDE
    32: 30.0,  # LOCAL_POSITION_NED
    230: 1.0,  # ESTIMATOR_STATUS
    245: 5.0,  # EXTENDED_SYS_STATE
    1: 5.0,  # SYS_STATUS
    147: 0.5,  # BATTERY_STATUS
}
ARMING_OK_MODES = {px4.MAIN_OFFBOARD, px4.MAIN_POSCTL, px4.MAIN_ALTCTL}
KNOWN_MODES = {
    px4.Px4Mode(px4.MAIN_MANUAL), px4.Px4Mode(px4.MAIN_STABILIZED), px4.ALTCTL, px4.POSCTL,
    px4.OFFBOARD, px4.LAND, px4.LOITER,
}


class SimVehicleConfig(BaseModel):
    """Ports and physics of the simulated PX4 (PX4 behaviour itself comes from parameters)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    listen_port: int = Field(default=14580, ge=0, le=65535, description="0 = any free port")
    peer_port: int = Field(default=14540, ge=1, le=65535, description="where to send first")
    sysid: int = Field(default=1, ge=1, le=255)
    physics_hz: float = Field(default=200.0, ge=50, le=2000)
    max_accel_z: float = Field(default=4.0, gt=0, le=20, description="m/s^2")
    yaw_tau_s: float = Field(default=0.15, gt=0, le=2, description="yaw-rate time constant")
    accel_bias_xy: tuple[float, float] = Field(
        default=(0.02, -0.015), description="IMU bias (N, E), m/s^2: drift when flow is absent"
    )
    accel_noise_m_s2: float = Field(default=0.1, ge=0, le=5,
                                    description="accelerometer white noise per sample (SIH's)")
    gyro_noise_rad_s: float = Field(default=0.01, ge=0, le=1,
                                    description="gyro white noise per sample (SIH's)")
    baro_offset_m: float = Field(
        default=-0.10, ge=-5, le=5, description="local z at rest on the ground (PX4 SITL: -0.10)"
    )
    baro_walk_m_per_sqrt_s: float = Field(default=0.002, ge=0, le=0.1,
                                           description="baro height random walk, m/sqrt(s)")
    seed: int = Field(default=0, ge=0, description="the baro random walk's seed")
    mag_declination_deg: float = Field(
        default=0.0, ge=-30, le=30,
        description="the site's magnetic declination, deg east; EKF2's heading is off by "
                    "EKF2_MAG_DECL minus this (no GPS: EKF2 cannot look it up)")
    battery_drain_pct_s: float = Field(default=0.05, ge=0, le=10)


@dataclass(frozen=True)
class TrueState:
    """Ground truth at sim time ``t`` (s). NED world, z down, floor at z = 0.

    The field order is part of the interface: the radar simulator builds these positionally.
    """

    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    armed: bool

    @property
    def altitude_m(self) -> float:
        """Height of the vehicle (and its radar) above the floor, m."""
        return -self.position[2]

    @property
    def body_velocity(self) -> tuple[float, float, float]:
        """Velocity in the yaw-rotated body frame: forward, right, down (m/s)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vn, ve, vd = self.velocity
        return c * vn + s * ve, -s * vn + c * ve, vd

    @property
    def slant_range_m(self) -> float:
        """Range from the downward radar along the body-down axis to the floor, m."""
        tilt = math.cos(self.roll) * math.cos(self.pitch)
        return self.altitude_m / max(tilt, 0.2)


class SimVehicle:
    """The simulated PX4; ``start()`` opens the UDP port and runs it on its own thread."""

    def __init__(self, config: SimVehicleConfig | None = None, clock: Clock | None = None,
                 params: dict[str, float] | None = None) -> None:
        self.config = config or SimVehicleConfig()
        self.clock = clock or WallClock()
        self.params: dict[str, tuple[float, int]] = dict(PX4_DEFAULTS)
        for name, value in (params or {}).items():
            if name not in self.params:
                raise ValueError(f"unknown simulated PX4 parameter {name!r}")
            self.params[name] = (value, self.params[name][1])
        self._mav = mavlink2.MAVLink(None, srcSystem=self.config.sysid,
                                     srcComponent=px4.COMP_ID_AUTOPILOT)
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] = (LOOPBACK, self.config.peer_port)
        self._latched = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._step_handlers: list[Callable[[TrueState], None]] = []
        self.statustexts: list[str] = []
        self.flow_quality_counts = [0, 0]  # OPTICAL_FLOW_RAD received with quality 0 / > 0
        self.mute = False  # True: send nothing (a one-way radio loss, for tests)
        # true state
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.armed = False
        self.mode = px4.POSCTL
        self.on_floor = True  # physical contact (the land detector decides "landed")
        self.thrust = 0.0
        c = self.config
        self.est = Estimator(self.params, c.accel_bias_xy, c.accel_noise_m_s2,
                             c.baro_offset_m, c.baro_walk_m_per_sqrt_s, c.seed,
                             c.gyro_noise_rad_s)
        self.land = LandDetector(self.params)
        self._vthrust = VerticalThrust(self.params, c.max_accel_z)
        self._t_dist_msg = -math.inf
        self._v_int = [0.0, 0.0]  # horizontal velocity integrator, m/s^2
        self._ramp = 0.0  # progress of PX4's take-off ramp, 0..1
        self._v_prev = (0.0, 0.0)
        self.battery_pct = 100.0
        self._t = self.clock.now()
        self._t_armed = -math.inf
        self._t_landed = -math.inf
        self._took_off = False
        self._sp: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # NED vel + yaw rate
        self._t_sp = -math.inf
        self._streams = dict(DEFAULT_STREAMS)
        self._next_stream: dict[int, float] = {}
        self._next_hb = 0.0
        self._truth = self._make_truth()

    # ---- public -------------------------------------------------------------------------
    @property
    def landed(self) -> bool:
        """PX4's land detector says landed (what EXTENDED_SYS_STATE reports)."""
        return self.land.landed

    @property
    def port(self) -> int:
        """The UDP port actually bound (useful with ``listen_port = 0``)."""
        if self._sock is None:
            raise RuntimeError("simulated PX4 not started")
        return int(self._sock.getsockname()[1])

    def param(self, name: str) -> float:
        return self.params[name][0]

    @property
    def stream_rates(self) -> dict[int, float]:
        """Current stream rate (Hz) per message id, as set by SET_MESSAGE_INTERVAL."""
        return dict(self._streams)

    def reset_streams(self) -> None:
        """Back to the default rates, as after a PX4 reboot."""
        self._streams = dict(DEFAULT_STREAMS)
        self._next_stream.clear()

    def truth(self) -> TrueState:
        """The latest ground truth (immutable snapshot, safe from any thread)."""
        return self._truth

    def on_step(self, handler: Callable[[TrueState], None]) -> None:
        """Call ``handler(truth)`` after every physics step (on the simulator thread)."""
        self._step_handlers.append(handler)

    def start(self) -> SimVehicle:
        if self._thread is not None:
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((LOOPBACK, self.config.listen_port))
        sock.setblocking(False)
        self._sock = sock
        self._t = self.clock.now()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-px4", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        step = 1.0 / self.config.physics_hz
        while not self._stop.is_set():
            sock = self._sock
            if sock is None:
                break
            ready, _, _ = select.select([sock], [], [], 0.002)
            if ready:
                self._drain(sock)
            now = self.clock.now()
            elapsed = min(now - self._t, 0.1)
            while elapsed >= step:
                self._step(step)
                elapsed -= step
                self._t += step
            if now - self._t > 0.1:
                self._t = now - elapsed
            self._timers(now)
            self._send_streams(now)

    def _drain(self, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not self._latched:
                self._peer, self._latched = addr, True
            try:
                msgs = self._mav.parse_buffer(data) or []
            except mavlink2.MAVError:
                continue
            for m in msgs:
                self._handle(m)

    def _send(self, msg: Any) -> None:
        if self._sock is None or self.mute:
            return
        with contextlib.suppress(OSError):
            self._sock.sendto(msg.pack(self._mav), self._peer)

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append(text)
        self._send(self._mav.statustext_encode(severity, text[:50].encode()))

    # ---- messages -----------------------------------------------------------------------
    def _handle(self, m: Any) -> None:
        t = m.get_type()
        if m.get_srcSystem() == self.config.sysid and m.get_srcComponent() == 1:
            return  # PX4 ignores commands from its own sys/comp id
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(m)
        elif t == "SET_MODE":
            mode = px4.Px4Mode.from_custom_mode(int(m.custom_mode))
            self._ack(m, 176, self._set_mode(mode))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(m)
        elif t == "OPTICAL_FLOW_RAD":
            self._flow(m)
        elif t == "DISTANCE_SENSOR":
            self._range(m)
        elif t in ("PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST"):
            self._param(m)

    def _ack(self, m: Any, command: int, result: int) -> None:
        self._send(self._mav.command_ack_encode(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _command(self, m: Any) -> None:
        cmd = int(m.command)
        if m.target_system != self.config.sysid or m.target_component not in (0, 1):
            self._ack(m, cmd, px4.RESULT_FAILED)
            return
        if cmd == px4.CMD_DO_SET_MODE:
            if not int(m.param1) & px4.MODE_FLAG_CUSTOM:
                self._ack(m, cmd, px4.RESULT_DENIED)
                return
            mode = px4.Px4Mode(int(m.param2), int(m.param3))
            self._ack(m, cmd, self._set_mode(mode))
        elif cmd == px4.CMD_COMPONENT_ARM_DISARM:
            self._ack(m, cmd, self._arm_disarm(m.param1, int(m.param2)))
        elif cmd == px4.CMD_NAV_LAND:
            if self.armed and not self.landed:
                self.mode = px4.LAND
            self._ack(m, cmd, px4.RESULT_ACCEPTED)
        elif cmd == px4.CMD_SET_MESSAGE_INTERVAL:
            self._ack(m, cmd, self._interval(m))
        else:
            self._ack(m, cmd, px4.RESULT_UNSUPPORTED)

    def _interval(self, m: Any) -> int:
        msg_id, interval = int(m.param1), float(m.param2)
        p7 = m.param7 if m.get_type() == "COMMAND_LONG" else m.z  # COMMAND_INT: z
        if msg_id == 0 or m.param3 or m.param4 or p7 or msg_id not in DEFAULT_STREAMS:
            return px4.RESULT_FAILED
        if interval < 0:
            self._streams[msg_id] = 0.0
        elif interval == 0:
            self._streams[msg_id] = DEFAULT_STREAMS[msg_id]
        else:
            self._streams[msg_id] = 1e6 / interval
        self._next_stream.pop(msg_id, None)
        return px4.RESULT_ACCEPTED

    def _offboard_signal(self) -> bool:
        return self._t - self._t_sp < self.param("COM_OF_LOSS_T") and self.est.valid

    def _can_run(self, mode: px4.Px4Mode) -> tuple[bool, str]:
        if mode == px4.LAND:
            return True, ""
        if mode == px4.OFFBOARD:
            return self._offboard_signal(), "no offboard signal"
        if mode == px4.LOITER:
            return False, "no global position (Hold needs GPS)"
        if mode in (px4.POSCTL, px4.ALTCTL):
            return False, "manual control lost (no RC)"
        return False, "mode needs manual control"

    def _set_mode(self, mode: px4.Px4Mode) -> int:
        if mode not in KNOWN_MODES:
            self._text(3, f"Mode {mode.main}/{mode.sub} unsupported")
            return px4.RESULT_DENIED
        if self.armed:
            ok, why = self._can_run(mode)
            if not ok:
                self._text(3, f"Switching to {mode.name} denied: {why}")
                return px4.RESULT_TEMPORARILY_REJECTED
        self.mode = mode
        return px4.RESULT_ACCEPTED

    def _arm_disarm(self, p1: float, p2: int) -> int:
        if p1 == 1.0:
            if self.armed:
                return px4.RESULT_ACCEPTED
            why = self._arming_denied()
            if why:
                self._text(3, f"Arming denied: {why}")
                return px4.RESULT_TEMPORARILY_REJECTED
            self.armed, self._t_armed, self._took_off, self._ramp = True, self._t, False, 0.0
            return px4.RESULT_ACCEPTED
        if p1 == 0.0:
            if not self.armed:
                return px4.RESULT_ACCEPTED
            if not self.landed and p2 != px4.FORCE_DISARM_MAGIC:
                self._text(3, "Disarming denied: not landed")
                return px4.RESULT_TEMPORARILY_REJECTED
            self._disarm()
            return px4.RESULT_ACCEPTED
        return px4.RESULT_DENIED

    def _arming_denied(self) -> str:
        if self.param("SYS_HAS_NUM_DIST") >= 1 and self._t - self._t_dist_msg > 1.0:
            return "Preflight Fail: distance sensor 0 missing"
        if self.param("SYS_HAS_NUM_OF") >= 1 and self._t - self.est.t_flow_msg > 1.0:
            return "Preflight Fail: optical flow sensor missing"
        if not self.est.valid:
            return "horizontal velocity estimate invalid"
        if not self.landed:
            return "not landed"
        if self.mode.main not in ARMING_OK_MODES:
            return f"{self.mode.name} does not allow arming"
        ok, why = self._can_run(self.mode)
        if not ok:
            return why
        return ""

    def _disarm(self) -> None:
        self.armed = False
        if self.mode == px4.LAND:
            self.mode = px4.POSCTL

    def _setpoint(self, m: Any) -> None:
        if m.target_system not in (0, self.config.sysid) or m.target_component not in (0, 1):
            return
        if m.coordinate_frame not in (px4.FRAME_LOCAL_NED, px4.FRAME_BODY_NED):
            self._text(2, "SET_POSITION_TARGET: coordinate frame unsupported")
            return
        if int(m.type_mask) & px4.TYPEMASK_IGNORE_VX_VY_VZ:
            self._text(4, "SET_POSITION_TARGET: velocity ignored, setpoint invalid")
            return
        vals = (m.vx, m.vy, m.vz, m.yaw_rate if not int(m.type_mask) & 2048 else 0.0)
        if not all(math.isfinite(x) for x in vals):
            return
        vx, vy, vz, rate = vals
        if m.coordinate_frame == px4.FRAME_BODY_NED:  # rotated by PX4's estimated yaw
            c, s = math.cos(self.yaw + self.yaw_error), math.sin(self.yaw + self.yaw_error)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        vmax = self.param("MPC_XY_VEL_MAX")
        h = math.hypot(vx, vy)
        if h > vmax:
            vx, vy = vx * vmax / h, vy * vmax / h
        self._sp = (vx, vy, vz, rate)
        self._t_sp = self._t

    @property
    def yaw_error(self) -> float:
        """EKF2's heading error (rad): from the magnetometer, referenced to EKF2_MAG_DECL
        instead of the site's declination. The whole estimate (velocity, position, the
        reported yaw) lives in a frame rotated by it, as on PX4."""
        return math.radians(self.param("EKF2_MAG_DECL") - self.config.mag_declination_deg)

    def _to_estimate_frame(self, n: float, e: float, sign: float = 1.0) -> tuple[float, float]:
        c, s = math.cos(sign * self.yaw_error), math.sin(sign * self.yaw_error)
        return c * n - s * e, s * n + c * e

    def _attitude(self) -> Attitude:
        """The attitude EKF2 estimates (true roll and pitch, its yaw)."""
        return Attitude(self._truth.roll, self._truth.pitch, self.yaw + self.yaw_error)

    def _flow(self, m: Any) -> None:
        self.flow_quality_counts[m.quality > 0] += 1
        self.est.flow(m, self._t, self._attitude(), self.landed)

    def _range(self, m: Any) -> None:
        if m.orientation != px4.ORIENTATION_PITCH_270_DOWN:
            return
        self._t_dist_msg = self._t
        self.est.range(m, self._t, self._attitude())

    def _param(self, m: Any) -> None:
        if m.target_system != self.config.sysid:
            return
        t = m.get_type()
        if t == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                self._param_value(name, i)
            return
        name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode()
        name = name.rstrip("\x00")
        names = list(self.params)
        if t == "PARAM_REQUEST_READ" and m.param_index >= 0:
            if m.param_index < len(names):
                self._param_value(names[m.param_index], m.param_index)
            return
        if name not in self.params:
            return  # PX4 stays silent about unknown names
        if t == "PARAM_SET":
            ptype = self.params[name][1]
            self.params[name] = (decode_param(m.param_value, ptype), ptype)
        self._param_value(name, names.index(name))

    def _param_value(self, name: str, index: int) -> None:
        value, ptype = self.params[name]
        self._send(self._mav.param_value_encode(
            name.encode(), encode_param(value, ptype), ptype, len(self.params), index))

    # ---- physics and estimator ----------------------------------------------------------
    def _target(self) -> tuple[float, float, float, float, bool]:
        """Velocity setpoint (NED, m/s), yaw rate, and whether horizontal control is on."""
        if self.mode == px4.OFFBOARD:
            return (*self._sp, True)
        if self.mode == px4.LAND:
            speed = self.param("MPC_LAND_SPEED")
            dist = self.est.dist_bottom
            low = not math.isfinite(dist) or dist <= 1.0
            # blind land: no valid local position, so no horizontal control (PX4's Descend)
            return 0.0, 0.0, min(speed, 0.4) if low else speed, 0.0, self.est.valid
        return 0.0, 0.0, 0.0, 0.0, True

    def _horizontal(self, tn: float, te: float, dt: float) -> tuple[float, float]:
        """PX4's velocity PID (acceleration units) on the estimated NE velocity, m/s^2."""
        e = self.est
        p, i, d = (self.param(f"MPC_XY_VEL_{k}_ACC") for k in "PID")
        err = (tn - e.vn, te - e.ve)
        dv = ((e.vn - self._v_prev[0]) / dt, (e.ve - self._v_prev[1]) / dt)
        self._v_prev = (e.vn, e.ve)
        acc = []
        for k in range(2):
            self._v_int[k] = max(-2.0, min(2.0, self._v_int[k] + i * err[k] * dt))
            acc.append(p * err[k] + self._v_int[k] - d * dv[k])
        h, most = math.hypot(*acc), self.param("MPC_ACC_HOR")
        if h > most:
            acc = [a * most / h for a in acc]
        return acc[0], acc[1]

    def _step(self, dt: float) -> None:
        e = self.est
        cfg = self.config
        descent_sp = math.nan
        if self.armed:
            tn, te, td, trate, horizontal = self._target()
            descent_sp = td
            if self.on_floor:  # PX4's anti-windup: no integration against the floor
                self._v_int = [0.0, 0.0]
                if not self._took_off:
                    self._vthrust.reset()
            ax, ay = self._horizontal(tn, te, dt) if horizontal else (0.0, 0.0)
            ax, ay = self._to_estimate_frame(ax, ay, -1.0)  # commanded in EKF2's frame
            spooled = self._t - self._t_armed >= self.param("COM_SPOOLUP_TIME")
            if self._ramp > 0.0 or (not self._took_off and spooled and td < 0):  # PX4's ramp
                self._ramp = min(1.0, self._ramp + dt / max(self.param("MPC_TKO_RAMP_T"), dt))
            if self._ramp < 1.0:
                v0 = -G / self.param("MPC_Z_VEL_P_ACC")  # upward limit at the ramp's start
                td = max(td, -(v0 + self._ramp * (max(-td, 0.0) - v0)))
            idle = (not self._took_off and self._ramp == 0.0) or (
                self._took_off and self.land.ground_contact.state)
            if idle:  # PX4: no thrust before take-off or once ground contact is detected
                self.thrust = self.param("MPC_THR_MIN")
                self._vthrust.reset()
            else:
                self.thrust = self._vthrust.thrust(td, e.vd, dt)
            az = self._vthrust.accel_down(self.thrust)
            self.yaw_rate += (trate - self.yaw_rate) * min(1.0, dt / cfg.yaw_tau_s)
        else:
            self.thrust = 0.0
            ax = ay = 0.0
            az = G if not self.on_floor else 0.0
            self.yaw_rate = 0.0
        if self.on_floor and az >= 0:  # resting on the floor (within the contact band)
            ax = ay = az = 0.0
            self.v = [0.0, 0.0, 0.0]
            self.p[2] = 0.0
            self.yaw_rate = 0.0
        if not self.on_floor:  # the thrust vector tilts with the attitude loop's lag
            lag = min(1.0, dt * self.param("MC_ROLL_P"))
            ax = self.a[0] + (ax - self.a[0]) * lag
            ay = self.a[1] + (ay - self.a[1]) * lag
        self.a = [ax, ay, az]
        for i in range(3):
            self.v[i] += self.a[i] * dt
            self.p[i] += self.v[i] * dt
        self.yaw = math.atan2(math.sin(self.yaw + self.yaw_rate * dt),
                              math.cos(self.yaw + self.yaw_rate * dt))
        if self.p[2] >= 0.0:  # floor contact
            self.p[2] = 0.0
            if self.v[2] > 0 or not self.on_floor:
                self.v = [0.0, 0.0, 0.0]
            self.on_floor = True
        elif self.p[2] < -0.005:
            if self.on_floor and self.armed:
                self._took_off = True
            self.on_floor = False
        was_landed = self.landed
        a_n, a_e = self._to_estimate_frame(self.a[0], self.a[1])  # the IMU, rotated by EKF2
        e.predict(self._t, dt, (a_n, a_e, self.a[2]), self.p[2], was_landed)
        self.land.update(LandInputs(self.armed, self.thrust, descent_sp, e.vd,
                                    math.hypot(e.vn, e.ve), e.dist_bottom, e.range_seen),
                         self._t)
        if self.landed and not was_landed:
            self._t_landed = self._t
        if self.armed:
            self.battery_pct = max(0.0, self.battery_pct - cfg.battery_drain_pct_s * dt)
        self._truth = self._make_truth()
        for handler in list(self._step_handlers):
            handler(self._truth)

    def _timers(self, now: float) -> None:
        t = self._t
        if self.armed:
            if self.mode == px4.OFFBOARD and not self.landed and not self._offboard_signal():
                if not self.est.valid:
                    self._text(1, "Failsafe: no local position, blind land")
                else:
                    self._text(1, "Failsafe: offboard lost (setpoints stopped), landing")
                self.mode = px4.LAND
            if (not self._took_off
                    and t - self._t_armed > self.param("COM_DISARM_PRFLT")
                    + self.param("COM_SPOOLUP_TIME")):
                self._text(6, "Disarmed: no takeoff")
                self._disarm()
            elif (self._took_off and self.landed
                  and t - self._t_landed > self.param("COM_DISARM_LAND")):
                self._text(6, "Landing detected, disarmed")
                self._disarm()

    def _make_truth(self) -> TrueState:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        a_fwd = c * self.a[0] + s * self.a[1]
        a_right = -s * self.a[0] + c * self.a[1]
        pitch = -math.atan2(a_fwd, G) if self.armed else 0.0
        roll = math.atan2(a_right, G) if self.armed else 0.0
        return TrueState(self._t, (self.p[0], self.p[1], self.p[2]),
                         (self.v[0], self.v[1], self.v[2]), roll, pitch, self.yaw,
                         self.yaw_rate, self.armed)

    # ---- outgoing streams ---------------------------------------------------------------
    def _send_streams(self, now: float) -> None:
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self._heartbeat()
        for msg_id, rate in self._streams.items():
            if rate <= 0:
                continue
            due = self._next_stream.get(msg_id, now)
            if now >= due:
                self._next_stream[msg_id] = max(due + 1.0 / rate, now)
                self._stream(msg_id)

    def _heartbeat(self) -> None:
        base = px4.MODE_FLAG_CUSTOM | px4.MODE_FLAG_STABILIZE
        if self.armed:
            base |= px4.MODE_FLAG_ARMED
        if self.mode.main == px4.MAIN_AUTO:
            base |= px4.MODE_FLAG_AUTO | px4.MODE_FLAG_GUIDED
        if self.armed:
            status = px4.STATE_CRITICAL if self.mode == px4.LAND and self._failsafe() else \
                px4.STATE_ACTIVE
        else:
            status = px4.STATE_STANDBY if not self._arming_denied() else px4.STATE_UNINIT
        self._send(self._mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4,
                                              base, self.mode.custom_mode, status))

    def _failsafe(self) -> bool:
        return bool(self.statustexts) and self.statustexts[-1].startswith("Failsafe")

    def _stream(self, msg_id: int) -> None:
        tr, e = self._truth, self.est
        t_ms = int(self._t * 1000) & 0xFFFFFFFF
        if msg_id == 30:
            yaw = math.atan2(math.sin(tr.yaw + self.yaw_error), math.cos(tr.yaw + self.yaw_error))
            self._send(self._mav.attitude_encode(t_ms, tr.roll, tr.pitch, yaw, 0.0, 0.0,
                                                 self.yaw_rate))
        elif msg_id == 32:
            self._send(self._mav.local_position_ned_encode(t_ms, e.pn, e.pe, e.pd,
                                                           e.vn, e.ve, e.vd))
        elif msg_id == 230:
            flags = px4.EST_ATTITUDE | px4.EST_VELOCITY_VERT | px4.EST_POS_VERT_ABS
            if e.valid:
                flags |= px4.EST_VELOCITY_HORIZ | px4.EST_POS_HORIZ_REL
            if self._t - e.t_range < 1.0:
                flags |= px4.EST_POS_VERT_AGL
            if self._t - e.t_flow_fused < 1.0 and not self.landed:
                flags |= px4.EST_PRED_POS_HORIZ_REL
            sd = math.sqrt(e.p_var)
            self._send(self._mav.estimator_status_encode(
                int(self._t * 1e6), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sd, 0.1))
        elif msg_id == 245:
            if self.landed:
                landed = px4.LANDED_ON_GROUND
            elif self.mode == px4.LAND:
                landed = px4.LANDED_LANDING
            else:
                landed = px4.LANDED_IN_AIR
            self._send(self._mav.extended_sys_state_encode(0, landed))
        elif msg_id == 1:
            health = 0x10000000 if not self._arming_denied() else 0
            volts = int(1000 * (14.0 + 2.8 * self.battery_pct / 100.0))
            self._send(self._mav.sys_status_encode(0, 0, health, 300, volts, 500,
                                                   int(self.battery_pct), 0, 0, 0, 0, 0, 0))
        elif msg_id == 147:
            volts = int(1000 * (14.0 + 2.8 * self.battery_pct / 100.0))
            cells = [volts] + [65535] * 9
            self._send(self._mav.battery_status_encode(0, 0, 0, 2500, cells, 500, -1, -1,
                                                       int(self.battery_pct)))
