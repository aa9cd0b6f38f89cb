"""PX4 facts shared by the agent and the simulated PX4: custom modes, flags, ids.

Sources: PX4 ``px4_custom_mode.h`` and MAVLink ``common.xml`` (see
docs/px4.md and https://mavlink.io/en/messages/common.html). PX4 puts its main mode in bits
16-23 and
its sub mode in bits 24-31 of HEARTBEAT.custom_mode; OFFBOARD does not set the AUTO base bit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

# MAVLink 2 must be chosen before pymavlink's mavutil is imported anywhere, or the first
# messages go out as MAVLink 1 and lose their extension fields (DISTANCE_SENSOR quality/fov).
os.environ.setdefault("MAVLINK20", "1")

# PX4 main modes
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
MAIN_TERMINATION = 10
# PX4 AUTO sub modes
AUTO_READY = 1
AUTO_TAKEOFF = 2
AUTO_LOITER = 3
AUTO_MISSION = 4
AUTO_RTL = 5
AUTO_LAND = 6

MAIN_NAMES = {
    MAIN_MANUAL: "MANUAL",
    MAIN_ALTCTL: "ALTCTL",
    MAIN_POSCTL: "POSCTL",
    MAIN_AUTO: "AUTO",
    MAIN_ACRO: "ACRO",
    MAIN_OFFBOARD: "OFFBOARD",
    MAIN_STABILIZED: "STABILIZED",
    8: "RATTITUDE",
    MAIN_TERMINATION: "TERMINATION",
    11: "ALTITUDE_CRUISE",
}
AUTO_NAMES = {
    AUTO_READY: "READY",
    AUTO_TAKEOFF: "TAKEOFF",
    AUTO_LOITER: "LOITER",
    AUTO_MISSION: "MISSION",
    AUTO_RTL: "RTL",
    AUTO_LAND: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}

# HEARTBEAT.base_mode bits
MODE_FLAG_CUSTOM = 1
MODE_FLAG_AUTO = 4
MODE_FLAG_GUIDED = 8
MODE_FLAG_STABILIZE = 16
MODE_FLAG_MANUAL = 64
MODE_FLAG_ARMED = 128

# MAV_STATE
STATE_UNINIT = 0
STATE_STANDBY = 3
STATE_ACTIVE = 4
STATE_CRITICAL = 5

# MAV_RESULT
RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "UNSUPPORTED_MAV_FRAME",
    10: "NOT_IN_CONTROL",
}
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4

# MAV_CMD ids used here
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_PREFLIGHT_STORAGE = 245  # param1: 0 load, 1 save the parameters to storage
CMD_COMPONENT_ARM_DISARM = 400
CMD_SET_MESSAGE_INTERVAL = 511
FORCE_DISARM_MAGIC = 21196

# EXTENDED_SYS_STATE.landed_state
LANDED_UNDEFINED = 0
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4

# ESTIMATOR_STATUS.flags
EST_ATTITUDE = 1
EST_VELOCITY_HORIZ = 2
EST_VELOCITY_VERT = 4
EST_POS_HORIZ_REL = 8
EST_POS_VERT_ABS = 32
EST_POS_VERT_AGL = 64
EST_PRED_POS_HORIZ_REL = 256

# SET_POSITION_TARGET_LOCAL_NED
FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
TYPEMASK_VELOCITY_YAW_RATE = 1479  # ignore x,y,z, ax,ay,az, yaw
TYPEMASK_IGNORE_VX_VY_VZ = 8 | 16 | 32

# MAV_SENSOR_ORIENTATION / MAV_DISTANCE_SENSOR
ORIENTATION_PITCH_270_DOWN = 25
DISTANCE_SENSOR_RADAR = 3

# MAVLink type/autopilot of our companion heartbeat
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8
COMP_ID_AUTOPILOT = 1
COMP_ID_ONBOARD_COMPUTER = 191


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 flight mode as (main, sub); ``name`` is e.g. ``OFFBOARD`` or ``AUTO.LAND``."""

    main: int
    sub: int = 0

    @property
    def name(self) -> str:
        main = MAIN_NAMES.get(self.main, f"MAIN{self.main}")
        if self.main == MAIN_AUTO:
            return f"AUTO.{AUTO_NAMES.get(self.sub, f'SUB{self.sub}')}"
        return main

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode encoding: main in bits 16-23, sub in bits 24-31."""
        return (self.main & 0xFF) << 16 | (self.sub & 0xFF) << 24

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        return cls((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


OFFBOARD = Px4Mode(MAIN_OFFBOARD)
POSCTL = Px4Mode(MAIN_POSCTL)
ALTCTL = Px4Mode(MAIN_ALTCTL)
LAND = Px4Mode(MAIN_AUTO, AUTO_LAND)
LOITER = Px4Mode(MAIN_AUTO, AUTO_LOITER)
