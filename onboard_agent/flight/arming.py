"""What to check when PX4 refuses to arm: its STATUSTEXT reasons -> the fix for this vehicle.

PX4 says why it refuses in STATUSTEXT ("Arming denied: ...", "Preflight Fail: ..."). A radar
vehicle has three usual causes, each with one fix; :func:`arming_hints` maps PX4's words
(matched case-insensitively on keywords, since the exact text differs between PX4 releases)
to them, and :func:`readiness_hints` says the same from the estimator flags when PX4 said
nothing.
"""

from __future__ import annotations

from collections.abc import Iterable

from onboard_agent.flight.telemetry import VehicleState

DISTANCE = (
    "distance sensor missing: PX4 has no DISTANCE_SENSOR from the agent. The agent sends one "
    "(radar, downward) with every flow message from its first radar frame; check that the "
    "agent's radar is streaming and that PX4 receives this link (connection string; on TELEM2 "
    "MAV_1_CONFIG = 102, MAV_1_MODE = 2), and that SYS_HAS_NUM_DIST is 1 for one radar"
)
FLOW = (
    "optical flow sensor missing: PX4 has no OPTICAL_FLOW_RAD from the agent; same checks as "
    "for the distance sensor, and SYS_HAS_NUM_OF = 1"
)
ESTIMATOR = (
    "estimator not ready: EKF2 fuses no flow yet. Apply the parameters (`batmobility px4 "
    "params --apply CONNECTION`: EKF2_OF_CTRL = 1, EKF2_RNG_CTRL = 1, EKF2_GPS_CTRL = 0), "
    "reboot PX4, keep the agent streaming flow on the ground for a few seconds and wait for "
    "ESTIMATOR_STATUS flags 2 (horizontal velocity) and 8 (relative position)"
)
GPS = ("GPS required: set SYS_HAS_GPS = 0 and COM_ARM_WO_GPS = 1 (`batmobility px4 params "
       "--apply CONNECTION`), then reboot PX4")

_RULES: tuple[tuple[tuple[str, ...], str], ...] = (
    (("distance",), DISTANCE),
    (("flow",), FLOW),
    (("gps", "gnss", "global position"), GPS),
    (("estimat", "ekf", "position", "velocity", "attitude"), ESTIMATOR),
)


def arming_hints(texts: Iterable[str]) -> list[str]:
    """The fixes for the refusal reasons among PX4's STATUSTEXTs ``texts`` (first match per
    text, each fix once, in the order PX4 said them)."""
    out: list[str] = []
    for text in texts:
        low = text.lower()
        if not any(w in low for w in ("denied", "fail", "missing", "not ready", "reject")):
            continue
        for words, hint in _RULES:
            if any(w in low for w in words):
                if hint not in out:
                    out.append(hint)
                break
    return out


def readiness_hints(state: VehicleState) -> list[str]:
    """Fixes from PX4's state itself: no link, or no valid horizontal estimate."""
    if not state.link_up:
        return ["no PX4 heartbeat: check the connection string (SITL on this machine: "
                "udpin:0.0.0.0:14540) and that PX4 runs"]
    return [] if state.velocity_valid else [ESTIMATOR]
