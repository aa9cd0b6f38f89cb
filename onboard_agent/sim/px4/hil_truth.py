"""Ground truth from a real PX4 SITL: HIL_STATE_QUATERNION (id 115) on SIH's simulator link.

For ``batmobility demo --px4 CONNECTION`` the radars are simulated but the vehicle is a real
PX4 SIH quadrotor: PX4 sends its true state at about 25 Hz to UDP 19410 (instance 0). This
module listens there and keeps the newest state as a :class:`~onboard_agent.sim.px4.vehicle.
TrueState` for the closed-loop radar renderers, so PX4's EKF2 flies on our radar flow alone.

Conversions: position NED (m) relative to the first message (latitude / longitude by a local
flat-earth approximation, altitude in mm above the first altitude, so the take-off spot is
z = 0); attitude quaternion (w, x, y, z, body -> NED) -> roll, pitch, yaw (rad); yaw rate =
body z rate (rad/s, level-flight approximation). Between messages the state is extrapolated
at constant velocity to the requested time.

Velocity: PX4 fills the int16 cm/s fields with ``lpos.vx * 1e2f``
(src/modules/mavlink/streams/HIL_STATE_QUATERNION.hpp), a float-to-integer conversion that
truncates toward zero, so any motion slower than 1 cm/s arrives as 0 and every speed up to
1 cm/s low. Rendering the radar from that value hides a hover's slow drift from the radar,
and so from EKF2. The accelerations do not help (PX4 writes m/s^2 into the mG fields, whole
numbers). The attitude does: the quaternion is SIH's true attitude as float32, and a SIH
multicopter accelerates only by tilting its thrust against SIH's linear drag
(``equations_of_motion``: thrust along body -z, drag -SIH_KDV x velocity, gravity), so
:func:`thrust_accel` gives the horizontal acceleration from it. :class:`AidedAxis` (north,
east) integrates that acceleration and corrects it with the quantized position (1e-7 deg,
about 1.1 cm) through a third-order observer (position, velocity, acceleration bias); its
velocity is held inside the interval the truncated velocity allows ([n, n + 1) cm/s for
n > 0, (n - 1, n] for n < 0, (-1, 1) for n = 0). Vertically :class:`QuantizedAxis` (a
second-order observer on the 1 mm altitude, same interval) is enough. On a first message
the link asks PX4 for HIL_STATE_QUATERNION at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL;
SIH's startup script streams it at 25 Hz): each sample adds attitude information.

Why it matters: the radar in the loop sees this velocity. The position-only observer this
replaced (0.7 rad/s on the 1.1 cm steps) erred by about 7 mm/s rms on a hover's jitter,
more than EKF2's own velocity error, and PX4 holds the radar's velocity, so SITL's loiter
figures up to 2026-12-21 measured the harness as much as PX4 (docs/px4.md).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.sim.px4.vehicle import TrueState

EARTH_RADIUS_M = 6_378_137.0
SIH_TRUTH_CONNECTION = "udpin:127.0.0.1:19410"
CM_S = 0.01  # the velocity fields' unit, m/s
OBSERVER_RAD_S = 0.7  # the vertical position observer's natural frequency (critically damped)
AIDED_RAD_S = 0.5  # the horizontal aided observer's triple pole, rad/s
G = 9.80665
SIH_HOME_DECLINATION_DEG = 3.4
"""Magnetic declination at SIH's default home (SIH_LOC_LAT0/LON0 47.397742 N, 8.545594 E) in
PX4's own world magnetic model table (lib/world_magnetic_model, bilinear: 3.41 deg east)."""
SIH_TILT_JITTER_MRAD = 1.5
"""How far SIH's attitude wanders about what its velocity loop asks, hovering at 1 m on the
radar flow, rms per axis, mrad (PX4 ulogs of 2026-12-24: vehicle_attitude_groundtruth against
vehicle_attitude_setpoint, 1.4-2.8 mrad, correlation time 0.1-0.2 s; true tilt 1.5-2.1 mrad
against the built-in vehicle's 0.4-0.5 mrad without it)."""
SIH_TILT_JITTER_TAU_S = 0.15
SIH_HEADING_ALIGN_SD_DEG = 2.1
"""EKF2's heading error at take-off in SIH with EKF2_MAG_DECL right, rms over 8 boots, deg
(ulogs of 2026-12-24: -1.5, +1.8, +0.5, +3.7, +0.4, +0.9, +3.7, +0.8 deg)."""
SIH_HEADING_CONVERGE_RAD = 1.6
"""Yaw turned in the air per e-fold of that error, rad (the same ulogs: 4.5 -> 0.8 deg over
160 deg of turns, 1.7 -> 0.2 deg over 196 deg)."""
SIH_DRAG_PER_S = 1.0  # SIH's linear drag over its mass: SIH_KDV 1.0 N/(m/s) / SIH_MASS 1.0 kg
TRUTH_RATE_HZ = 250.0  # HIL_STATE_QUATERNION rate asked of PX4 (SIH steps at 250 Hz)
MSG_HIL_STATE_QUATERNION = 115
RESET_M = 0.2  # a position error beyond this resets the observer to the message (a jump)


class QuantizedAxis:
    """One axis of true motion from a quantized position and a truncated velocity (module
    doc). ``update`` returns (position m, velocity m/s)."""

    def __init__(self, omega: float = OBSERVER_RAD_S) -> None:
        self.k_pos = 2.0 * omega  # critically damped: s^2 + 2 w s + w^2
        self.k_vel = omega * omega
        self.p: float | None = None
        self.v = 0.0

    @staticmethod
    def bounds(v_trunc: float) -> tuple[float, float]:
        """The velocities (m/s) that a toward-zero truncation to whole cm/s maps to ``v_trunc``."""
        n = round(v_trunc / CM_S)
        if n > 0:
            return n * CM_S, (n + 1) * CM_S
        if n < 0:
            return (n - 1) * CM_S, n * CM_S
        return -CM_S, CM_S

    def update(self, p_meas: float, v_trunc: float, dt: float) -> tuple[float, float]:
        lo, hi = self.bounds(v_trunc)
        if self.p is None or dt <= 0.0 or dt > 1.0 or abs(p_meas - self.p) > RESET_M:
            self.p, self.v = p_meas, v_trunc
            return self.p, self.v
        self.p += self.v * dt
        err = p_meas - self.p
        self.p += self.k_pos * err * dt
        self.v = min(max(self.v + self.k_vel * err * dt, lo), hi)
        return self.p, self.v


class AidedAxis:
    """One horizontal axis of true motion from a quantized position, a truncated velocity and
    the acceleration the attitude implies (module doc). ``update`` returns (position m,
    velocity m/s)."""

    def __init__(self, omega: float = AIDED_RAD_S) -> None:
        self.k = (3.0 * omega, 3.0 * omega ** 2, omega ** 3)  # poles at -omega (triple)
        self.p: float | None = None
        self.v = 0.0
        self.bias = 0.0  # acceleration the attitude model misses, m/s^2
        self._thrust = 0.0

    def update(self, p_meas: float, v_trunc: float, thrust_acc: float, drag_per_s: float,
               dt: float) -> tuple[float, float]:
        """``thrust_acc``: this axis' thrust acceleration at the message (m/s^2); the drag
        ``-drag_per_s x v`` is added here; between messages the thrust term is linear."""
        lo, hi = QuantizedAxis.bounds(v_trunc)
        if self.p is None or dt <= 0.0 or dt > 1.0 or abs(p_meas - self.p) > RESET_M:
            self.p, self.v, self.bias, self._thrust = p_meas, v_trunc, 0.0, thrust_acc
            return self.p, self.v
        a = 0.5 * (self._thrust + thrust_acc) + self.bias - drag_per_s * self.v
        self._thrust = thrust_acc
        self.p += self.v * dt + 0.5 * a * dt * dt
        self.v += a * dt
        err = p_meas - self.p
        k1, k2, k3 = self.k
        self.p += k1 * err * dt
        self.v = min(max(self.v + k2 * err * dt, lo), hi)
        self.bias += k3 * err * dt
        return self.p, self.v


def thrust_accel(q: tuple[float, float, float, float], v_down: float,
                 drag_per_s: float = SIH_DRAG_PER_S) -> tuple[float, float]:
    """North and east acceleration (m/s^2) of SIH's thrust at attitude ``q`` (w, x, y, z,
    body -> NED), its magnitude taken from the vertical balance (vertical acceleration
    neglected): thrust / mass = (g - drag x v_down) / R33, acting along -(R13, R23)."""
    w, x, y, z = q
    r13, r23, r33 = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
    f = (G - drag_per_s * v_down) / max(r33, 0.2)
    return -f * r13, -f * r23


def quaternion_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(w, x, y, z) body -> NED -> (roll, pitch, yaw) rad (ZYX)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class HilTruth:
    """Listens for HIL_STATE_QUATERNION and serves the newest true state (thread-safe)."""

    def __init__(self, connection: str = SIH_TRUTH_CONNECTION,
                 on_state: Callable[[TrueState], None] | None = None,
                 rate_hz: float = TRUTH_RATE_HZ, drag_per_s: float = SIH_DRAG_PER_S) -> None:
        self.on_state = on_state
        self.rate_hz = rate_hz
        self.drag_per_s = drag_per_s
        try:
            self._conn: Any = mavutil.mavlink_connection(connection, source_system=255)
        except (OSError, ValueError) as exc:
            raise UserError(f"px4 truth link {connection!r}: cannot open ({exc})") from None
        self._lock = threading.Lock()
        self._origin: tuple[float, float, float] | None = None
        self._state: TrueState | None = None
        self._at = 0.0  # time.monotonic() of the newest message
        self._axes = (AidedAxis(), AidedAxis())
        self._up = QuantizedAxis()
        self._asks: list[tuple[float, int]] = []  # (monotonic time, messages) per request
        self._t_msg: float | None = None  # the newest message's time, s
        self.messages = 0
        self._reader = Background("hil-truth", self._run)
        self._stop = self._reader.stopping

    def start(self) -> HilTruth:
        self._reader.start()
        return self

    def close(self) -> None:
        self._reader.stop()  # also when never started
        self._conn.close()

    def wait(self, timeout_s: float) -> bool:
        """True once a first state has arrived."""
        deadline = time.monotonic() + timeout_s
        while self._state is None and time.monotonic() < deadline:
            time.sleep(0.02)
        return self._state is not None

    def truth(self) -> TrueState:
        """The newest state, extrapolated to now (vehicle at rest at the origin before any)."""
        with self._lock:
            s, at = self._state, self._at
        now = time.monotonic()
        if s is None:
            return TrueState(now, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, False)
        dt = min(now - at, 0.2)
        pos = tuple(p + v * dt for p, v in zip(s.position, s.velocity, strict=True))
        return TrueState(now, pos, s.velocity, s.roll, s.pitch, s.yaw + s.yaw_rate * dt,  # type: ignore[arg-type]
                         s.yaw_rate, s.armed)

    def _maybe_ask_rate(self, m: Any, now: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION at ``rate_hz``, sent back to
        the sender (SIH's link answers on the port it sends from): on the first message, and
        twice more 2 s apart while fewer than half as many arrive."""
        if self.rate_hz <= 0 or len(self._asks) >= 3:
            return
        if self._asks:
            t_ask, n_ask = self._asks[-1]
            if now - t_ask < 2.0 or (self.messages - n_ask) / (now - t_ask) >= 0.5 * self.rate_hz:
                return
        self._asks.append((now, self.messages))
        # without a return address (a connection that cannot send) PX4's rate stays
        with contextlib.suppress(OSError, AttributeError):
            self._conn.mav.command_long_send(
                m.get_srcSystem(), m.get_srcComponent(), px4.CMD_SET_MESSAGE_INTERVAL, 0,
                MSG_HIL_STATE_QUATERNION, 1e6 / self.rate_hz, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._conn.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=0.2)
            if msg is not None:
                self._update(msg)

    def _update(self, m: Any) -> None:
        lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
        if self._origin is None:
            self._origin = (lat, lon, alt)
        lat0, lon0, alt0 = self._origin
        north = math.radians(lat - lat0) * EARTH_RADIUS_M
        east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        roll, pitch, yaw = quaternion_to_euler(tuple(m.attitude_quaternion))
        now = time.monotonic()
        t_msg = m.time_usec * 1e-6 if m.time_usec > 0 else now  # PX4's time when it has one
        dt = t_msg - self._t_msg if self._t_msg is not None else 0.0
        self._t_msg = t_msg
        self._maybe_ask_rate(m, now)
        down = self._up.update(-(alt - alt0), m.vz * CM_S, dt)
        acc = thrust_accel(tuple(m.attitude_quaternion), down[1], self.drag_per_s)
        track = [ax.update(p, v * CM_S, a, self.drag_per_s, dt) for ax, p, v, a in zip(
            self._axes, (north, east), (m.vx, m.vy), acc, strict=True)]
        state = TrueState(now, (track[0][0], track[1][0], down[0]),
                          (track[0][1], track[1][1], down[1]), roll, pitch, yaw,
                          float(m.yawspeed), True)
        with self._lock:
            self._state, self._at = state, state.t
            self.messages += 1
        if self.on_state is not None:
            self.on_state(state)
