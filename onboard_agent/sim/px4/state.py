"""The simulated PX4's state and configuration, shared by its services.

:class:`VehicleState` holds what the services of :class:`~onboard_agent.sim.px4.vehicle.SimVehicle`
read and write (true state, mode, arming, setpoint, parameters, estimator, land detector,
stream rates, the MAVLink socket or memory wire) and the helpers they all use: ``param``, sending
(``_send``, ``_text``), EKF2's heading frame and the truth snapshot. The services:
:mod:`.endpoint` (MAVLink messages in and out, the parameter protocol), :mod:`.modes` (modes,
arming, failsafes, auto-disarm), :mod:`.dynamics` (controller and physics), with the
estimator in :mod:`.estimator` and the land detector in :mod:`.land`.
"""

from __future__ import annotations

import contextlib
import math
import socket
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.background import Background
from onboard_agent.flight import px4
from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.sim.px4.estimator import Attitude, Estimator, newest_at
from onboard_agent.sim.px4.land import G, LandDetector, VerticalThrust
from onboard_agent.sim.px4.params import PX4_DEFAULTS
from onboard_agent.sim.px4.wire import MemoryWire

LOOPBACK = "127.0.0.1"
TILT_HISTORY_S = 0.5
"""Roll and pitch kept for fusion at a measurement's time, s: longer than any EKF2 delay."""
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
    drag_per_s: float = Field(
        default=0.0, ge=0, le=10,
        description="linear drag over mass, 1/s: acceleration -drag x velocity against the "
                    "thrust (SIH: SIH_KDV 1.0 N/(m/s) / SIH_MASS 1.0 kg = 1.0)")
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
    tilt_jitter_mrad: float = Field(
        default=0.0, ge=0, le=50,
        description="rms of the attitude's wander about what the velocity loop asks, mrad "
                    "(in the air): PX4's attitude and rate loops on a noisy IMU and lagging "
                    "motors; SIH hovering: hil_truth.SIH_TILT_JITTER_MRAD")
    tilt_jitter_tau_s: float = Field(default=0.15, gt=0, le=5,
                                     description="its correlation time, s")
    heading_align_sd_deg: float = Field(
        default=0.0, ge=0, le=30,
        description="EKF2's heading error after its magnetometer alignment, rms, deg (one draw "
                    "per boot, from the seed); it decays as the vehicle turns in the air "
                    "(EKF2 learns the magnetometer's biases): SIH: hil_truth.SIH_HEADING_*")
    heading_converge_rad: float = Field(
        default=1.6, gt=0, le=50, description="yaw turned in the air per e-fold of that error, rad")
    seed: int = Field(default=0, ge=0, description="seed of the baro random walk, the attitude "
                                                    "jitter and the heading alignment")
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


class VehicleState:
    """State and shared helpers of the simulated PX4 (module docstring)."""

    def __init__(self, config: SimVehicleConfig | None = None, clock: Clock | None = None,
                 params: dict[str, float] | None = None, wire: MemoryWire | None = None) -> None:
        self.config = config or SimVehicleConfig()
        self.wire = wire  # None: UDP on 127.0.0.1 (config's ports)
        self.clock = clock or WallClock()
        self.params: dict[str, tuple[float, int]] = dict(PX4_DEFAULTS)
        for name, value in (params or {}).items():
            if name not in self.params:
                raise ValueError(f"unknown simulated PX4 parameter {name!r}")
            self.params[name] = (value, self.params[name][1])
        self.stored_params = dict(self.params)  # what a reboot would load (PREFLIGHT_STORAGE)
        self._mav = mavlink2.MAVLink(None, srcSystem=self.config.sysid,
                                     srcComponent=px4.COMP_ID_AUTOPILOT)
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] = (LOOPBACK, self.config.peer_port)
        self._latched = False
        # the loop SimVehicle defines
        self._loop = Background("sim-px4", self._run, clock=self.clock)
        self._stop = self._loop.stopping
        self._step_handlers: list[Callable[[TrueState], None]] = []
        self.statustexts: list[str] = []
        self.flow_quality_counts = [0, 0]  # OPTICAL_FLOW_RAD received with quality 0 / > 0
        self.mute = False  # True: send nothing (a one-way radio loss, for tests)
        # true state
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]  # true acceleration, NED m/s^2
        self.a_thrust = [0.0, 0.0]  # horizontal thrust acceleration (the attitude's lean)
        self.tilt_jitter = [0.0, 0.0]  # the attitude's wander (N, E lean), rad
        self.tilt_flown = [0.0, 0.0]  # the lean EKF2's tilt error makes PX4 fly (N, E), rad
        self._jitter_rng = np.random.default_rng([self.config.seed, 1])
        # EKF2's heading alignment error (rad): drawn once per boot, decays as the vehicle turns
        self.heading_offset = math.radians(self.config.heading_align_sd_deg) * float(
            np.random.default_rng([self.config.seed, 2]).standard_normal())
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
        self._tilts: deque[tuple[float, float, float]] = deque()  # (t, roll, pitch), rad

    def _run(self) -> None:
        """The simulator thread's loop (:class:`~.vehicle.SimVehicle`)."""
        raise NotImplementedError

    # ---- shared helpers -----------------------------------------------------------------
    @property
    def landed(self) -> bool:
        """PX4's land detector says landed (what EXTENDED_SYS_STATE reports)."""
        return self.land.landed

    def param(self, name: str) -> float:
        return self.params[name][0]

    def _send(self, msg: Any) -> None:
        if self.mute:
            return
        if self.wire is not None:
            self.wire.to_agent.put(msg.pack(self._mav))
            return
        if self._sock is None:
            return
        with contextlib.suppress(OSError):
            self._sock.sendto(msg.pack(self._mav), self._peer)

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append(text)
        self._send(self._mav.statustext_encode(severity, text[:50].encode()))

    @property
    def yaw_error(self) -> float:
        """EKF2's heading error (rad): from the magnetometer, referenced to EKF2_MAG_DECL
        instead of the site's declination. The whole estimate (velocity, position, the
        reported yaw) lives in a frame rotated by it, as on PX4."""
        return (math.radians(self.param("EKF2_MAG_DECL") - self.config.mag_declination_deg)
                + self.heading_offset)

    def _to_estimate_frame(self, n: float, e: float, sign: float = 1.0) -> tuple[float, float]:
        c, s = math.cos(sign * self.yaw_error), math.sin(sign * self.yaw_error)
        return c * n - s * e, s * n + c * e

    def _attitude(self) -> Attitude:
        """The attitude EKF2 estimates (true roll and pitch, its yaw)."""
        return Attitude(self._truth.roll, self._truth.pitch, self.yaw + self.yaw_error)

    def _record_tilt(self) -> None:
        """Keep the roll and pitch of the last :data:`TILT_HISTORY_S` (one per step)."""
        tr = self._truth
        self._tilts.append((tr.t, tr.roll, tr.pitch))
        while self._tilts and self._tilts[0][0] < tr.t - TILT_HISTORY_S:
            self._tilts.popleft()

    def _attitude_at(self, t: float) -> Attitude:
        """The attitude EKF2 has at its fusion time ``t`` (s): roll and pitch then (the
        newest step at or before ``t``; now when none is kept), its yaw now (the heading
        moves slowly against the tilt). EKF2 fuses a measurement against the state at the
        time it says it was taken, so a range's tilt correction and a flow's rotation use
        the attitude then, not at arrival."""
        best = newest_at(self._tilts, t)
        if best is None:
            return self._attitude()
        return Attitude(best[1], best[2], self.yaw + self.yaw_error)

    def _make_truth(self) -> TrueState:
        """Roll and pitch lean the thrust: along the horizontal thrust acceleration (the
        true acceleration plus the drag it works against), the attitude's jitter and the lean
        EKF2's tilt error makes it fly included."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lean_n = self.a_thrust[0] + G * (self.tilt_jitter[0] + self.tilt_flown[0])
        lean_e = self.a_thrust[1] + G * (self.tilt_jitter[1] + self.tilt_flown[1])
        a_fwd = c * lean_n + s * lean_e
        a_right = -s * lean_n + c * lean_e
        pitch = -math.atan2(a_fwd, G) if self.armed else 0.0
        roll = math.atan2(a_right, G) if self.armed else 0.0
        return TrueState(self._t, (self.p[0], self.p[1], self.p[2]),
                         (self.v[0], self.v[1], self.v[2]), roll, pitch, self.yaw,
                         self.yaw_rate, self.armed)
