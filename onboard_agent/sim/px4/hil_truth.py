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
numbers). :class:`QuantizedAxis` recovers the velocity per axis: a second-order observer
tracks the quantized position (1e-7 deg, about 1.1 cm, horizontally; 1 mm vertically) and
its velocity state is held inside the interval the truncated velocity allows ([n, n + 1)
cm/s for n > 0, (n - 1, n] for n < 0, (-1, 1) for n = 0). A constant drift is recovered
exactly; position quantization leaves a ripple of a few mm/s at drifts of a few mm/s.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.sim.px4.vehicle import TrueState

EARTH_RADIUS_M = 6_378_137.0
SIH_TRUTH_CONNECTION = "udpin:127.0.0.1:19410"
CM_S = 0.01  # the velocity fields' unit, m/s
OBSERVER_RAD_S = 0.7  # the position observer's natural frequency (critically damped)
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
                 on_state: Callable[[TrueState], None] | None = None) -> None:
        self.on_state = on_state
        try:
            self._conn: Any = mavutil.mavlink_connection(connection, source_system=255)
        except (OSError, ValueError) as exc:
            raise UserError(f"px4 truth link {connection!r}: cannot open ({exc})") from None
        self._lock = threading.Lock()
        self._origin: tuple[float, float, float] | None = None
        self._state: TrueState | None = None
        self._at = 0.0  # time.monotonic() of the newest message
        self._axes = (QuantizedAxis(), QuantizedAxis(), QuantizedAxis())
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
        track = [ax.update(p, v / 100.0, dt) for ax, p, v in zip(
            self._axes, (north, east, -(alt - alt0)), (m.vx, m.vy, m.vz), strict=True)]
        state = TrueState(now, (track[0][0], track[1][0], track[2][0]),
                          (track[0][1], track[1][1], track[2][1]), roll, pitch, yaw,
                          float(m.yawspeed), True)
        with self._lock:
            self._state, self._at = state, state.t
            self.messages += 1
        if self.on_state is not None:
            self.on_state(state)
