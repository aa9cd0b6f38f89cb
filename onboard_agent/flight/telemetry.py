"""Telemetry from PX4 -> one typed :class:`VehicleState` for the agent and the ground station.

:class:`Telemetry` subscribes to a :class:`~onboard_agent.flight.link.MavLink` and folds
HEARTBEAT (PX4 main/sub mode, armed bit, system status), ATTITUDE (rad, rad/s),
LOCAL_POSITION_NED (m, m/s, NED, z down), ESTIMATOR_STATUS (flags), EXTENDED_SYS_STATE
(landed state), SYS_STATUS / BATTERY_STATUS (V, %), STATUSTEXT and COMMAND_ACK into an
immutable snapshot. ``state`` is safe to read from any thread; ``wait_for(pred, timeout)``
blocks until a snapshot satisfies ``pred``. ``asdict()`` gives a JSON-ready dict.

Heights are above the ground, not above PX4's EKF origin: PX4's local z on the ground is
wherever its height reference (baro) put the origin (-0.10 m in PX4 SITL), and it drifts.
:meth:`Telemetry.observe_range` takes every range the agent sends to PX4 (the downward
radar's slant range, m) and keeps ``ground_z``, the local z of the ground under the vehicle:
PX4's z itself while EXTENDED_SYS_STATE says on ground, else ``z + range * cos(roll) *
cos(pitch)`` low-passed with :data:`GROUND_TAU_S` while the range is valid (PX4's
dist_bottom, computed the same way). Below the radar's minimum range the last ground is
kept, so ``height_m = ground_z - z`` stays continuous through take-off and touchdown.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from onboard_agent.flight import px4
from onboard_agent.flight.link import MavLink

LANDED_NAMES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
GROUND_TAU_S = 0.2  # time constant of the ground estimate from radar ranges, s
POSITION_MAX_AGE_S = 0.5  # an older LOCAL_POSITION_NED is not flown on (hold, memory), s


@dataclass(frozen=True)
class VehicleState:
    """The latest PX4 telemetry. Times are the agent clock's seconds (``t_*``)."""

    link_up: bool = False
    armed: bool = False
    main_mode: int = 0
    sub_mode: int = 0
    system_status: int = 0
    t_heartbeat: float = float("-inf")
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    t_position: float = float("-inf")
    estimator_flags: int = 0
    landed_state: int = 0
    battery_voltage_v: float = float("nan")
    battery_remaining_pct: int = -1
    prearm_ok: bool = False
    statustext: tuple[str, ...] = field(default_factory=tuple)
    last_ack: tuple[int, int] | None = None  # (command, MAV_RESULT)
    ground_z: float = math.nan  # local z (NED, m) of the ground under the vehicle; NaN: unknown
    t_range: float = float("-inf")  # clock time of the last valid radar range

    @property
    def mode(self) -> px4.Px4Mode:
        return px4.Px4Mode(self.main_mode, self.sub_mode)

    @property
    def mode_name(self) -> str:
        return self.mode.name

    @property
    def velocity_valid(self) -> bool:
        """ESTIMATOR_STATUS says horizontal velocity and relative position are valid."""
        need = px4.EST_VELOCITY_HORIZ | px4.EST_POS_HORIZ_REL
        return self.estimator_flags & need == need

    @property
    def landed(self) -> bool:
        return self.landed_state == px4.LANDED_ON_GROUND

    @property
    def in_air(self) -> bool:
        return self.landed_state in (px4.LANDED_IN_AIR, px4.LANDED_TAKEOFF, px4.LANDED_LANDING)

    @property
    def height_m(self) -> float:
        """Height above the ground (m): ``ground_z - z``; ``-z`` before any ground is known."""
        return self.ground_z - self.z if math.isfinite(self.ground_z) else -self.z

    def asdict(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(
            mode=self.mode_name,
            landed_state_name=LANDED_NAMES.get(self.landed_state, "?"),
            velocity_valid=self.velocity_valid,
            height_m=self.height_m,
            ground_z=self.ground_z if math.isfinite(self.ground_z) else None,
        )
        return d


class Telemetry:
    """Folds PX4 messages from a link into a :class:`VehicleState`."""

    def __init__(self, link: MavLink, keep_statustext: int = 20) -> None:
        self.link = link
        self.clock = link.clock
        self._state = VehicleState()
        self._cv = threading.Condition()
        self._texts: deque[str] = deque(maxlen=keep_statustext)
        self._listeners: list[Callable[[VehicleState], None]] = []
        link.subscribe(self._on_message)
        link.on_link_change(self._on_link)

    @property
    def state(self) -> VehicleState:
        return self._state

    def position_fresh(self) -> bool:
        """PX4's local position arrived within :data:`POSITION_MAX_AGE_S`."""
        return self.clock.now() - self._state.t_position <= POSITION_MAX_AGE_S

    def on_update(self, listener: Callable[[VehicleState], None]) -> None:
        """Call ``listener(state)`` after every update (on the link's I/O thread)."""
        self._listeners.append(listener)

    def wait_for(self, pred: Callable[[VehicleState], bool], timeout_s: float) -> bool:
        """Block (clock time) until ``pred(state)``; True when it held before the timeout."""
        end = self.clock.now() + timeout_s
        with self._cv:
            while not pred(self._state):
                left = end - self.clock.now()
                if left <= 0:
                    return False
                self.clock.wait_cv(self._cv, min(left, 0.05))
            return True

    def _set(self, **changes: Any) -> None:
        with self._cv:
            self._state = replace(self._state, **changes)
            self._cv.notify_all()
        for listener in list(self._listeners):
            listener(self._state)

    def _on_link(self, up: bool) -> None:
        self._set(link_up=up)

    def observe_range(self, range_m: float | None) -> None:
        """One downward range the agent sent to PX4 (slant, m), or None when it was invalid."""
        if range_m is None or not math.isfinite(range_m):
            return
        s = self._state
        now = self.clock.now()
        if s.landed or now - s.t_position > 1.0:
            self._set(t_range=now)
            return
        ground = s.z + range_m * math.cos(s.roll) * math.cos(s.pitch)
        if math.isfinite(s.ground_z):
            a = 1.0 - math.exp(-min(now - s.t_range, 1.0) / GROUND_TAU_S)
            ground = s.ground_z + a * (ground - s.ground_z)
        self._set(ground_z=ground, t_range=now)

    def _on_message(self, m: Any) -> None:
        t = m.get_type()
        now = self.clock.now()
        if t == "HEARTBEAT":
            mode = px4.Px4Mode.from_custom_mode(int(m.custom_mode))
            self._set(
                link_up=True,
                armed=bool(m.base_mode & px4.MODE_FLAG_ARMED),
                main_mode=mode.main,
                sub_mode=mode.sub,
                system_status=int(m.system_status),
                t_heartbeat=now,
            )
        elif t == "ATTITUDE":
            self._set(
                roll=m.roll, pitch=m.pitch, yaw=m.yaw,
                roll_rate=m.rollspeed, pitch_rate=m.pitchspeed, yaw_rate=m.yawspeed,
            )
        elif t == "LOCAL_POSITION_NED":
            ground = m.z if self._state.landed else self._state.ground_z
            self._set(x=m.x, y=m.y, z=m.z, vx=m.vx, vy=m.vy, vz=m.vz, t_position=now,
                      ground_z=ground)
        elif t == "ESTIMATOR_STATUS":
            self._set(estimator_flags=int(m.flags))
        elif t == "EXTENDED_SYS_STATE":
            self._set(landed_state=int(m.landed_state))
        elif t == "SYS_STATUS":
            self._set(
                prearm_ok=bool(m.onboard_control_sensors_health & 0x10000000),
                battery_voltage_v=(m.voltage_battery / 1000.0 if m.voltage_battery != 65535
                                   else float("nan")),  # UINT16_MAX = unknown
                battery_remaining_pct=int(m.battery_remaining),
            )
        elif t == "BATTERY_STATUS":
            self._set(battery_remaining_pct=int(m.battery_remaining))
        elif t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")
            self._texts.append(f"[{m.severity}] {text.rstrip(chr(0))}")
            self._set(statustext=tuple(self._texts))
        elif t == "COMMAND_ACK":
            self._set(last_ack=(int(m.command), int(m.result)))
