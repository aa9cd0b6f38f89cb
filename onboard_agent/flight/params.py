"""The PX4 parameters a radar-flow vehicle needs, and reading/writing them over MAVLink.

:func:`recommended_params` lists what to set on an unmodified PX4 (v1.16+) so that EKF2 fuses
our OPTICAL_FLOW_RAD + DISTANCE_SENSOR without GPS and offboard loss lands the vehicle
(docs/px4.md, Parameters). :class:`ParamClient` writes them with
PARAM_SET and confirms each by the PARAM_VALUE echo, or reads them with PARAM_REQUEST_READ,
and saves them with MAV_CMD_PREFLIGHT_STORAGE: PX4's own autosave runs a moment after the
last change, so a reboot right after the writes would otherwise lose them.
Integer parameters travel bytewise in the float field (PX4's convention): :func:`encode_param`.
"""

from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass
from typing import Any, Protocol

from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.flight.link import MavLink


class _DownRadar(Protocol):
    @property
    def active_time_ms(self) -> float: ...


class Profile(Protocol):
    """What the recommendations read of the profile flown (``radar.profile.Profile`` has
    it; the flight package does not import the radar package): its name, the downward
    radar's chirp time per frame and the span EKF2_RNG_DELAY is set for, ms."""

    @property
    def name(self) -> str: ...
    @property
    def down(self) -> _DownRadar: ...
    @property
    def range_span_ms(self) -> float: ...


PARAM_INT32 = 6  # MAV_PARAM_TYPE_INT32
PARAM_REAL32 = 9  # MAV_PARAM_TYPE_REAL32
LATENCY_MS = 5.0
"""Default latency from a frame's last chirp to its flow and range at PX4, ms: the agent's
processing (p50 4-6 ms in the demo and SITL flights, docs/results.md) plus the link."""


def encode_param(value: float, ptype: int) -> float:
    """The float carried on the wire: an INT32 parameter is its 4 bytes read as a float32.

    Ints whose bit pattern is a signalling NaN (-8388607..-4194305 and 2139095041..2143289343)
    cannot survive a float conversion; no PX4 parameter uses such values.
    """
    if ptype == PARAM_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def decode_param(wire: float, ptype: int) -> float:
    """Inverse of :func:`encode_param`."""
    if ptype == PARAM_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


@dataclass(frozen=True)
class Param:
    """One PX4 parameter to set: value, MAVLink type, why, and whether PX4 needs a reboot."""

    name: str
    value: float
    ptype: int
    why: str
    reboot: bool = False

    @property
    def shown(self) -> str:
        return str(int(self.value)) if self.ptype == PARAM_INT32 else f"{self.value:g}"


def recommended_params(
    min_distance_m: float, max_distance_m: float, max_flow_rad_s: float, flow_delay_ms: float,
    range_delay_ms: float, mag_decl_deg: float | None = None,
) -> list[Param]:
    """PX4 settings for flow + range from this radar and no GPS (values from its limits).
    ``mag_decl_deg``: the site's magnetic declination (deg east); None leaves PX4's."""
    for name, ms in (("flow", flow_delay_ms), ("range", range_delay_ms)):
        if not (math.isfinite(ms) and 0 <= ms <= 300):
            raise UserError(f"{name} delay {ms!r} ms: must be within [0, 300] "
                            "(EKF2_OF_DELAY / EKF2_RNG_DELAY)")
    if mag_decl_deg is not None and not (math.isfinite(mag_decl_deg)
                                         and -180 <= mag_decl_deg <= 180):
        raise UserError(f"magnetic declination {mag_decl_deg!r} deg: must be within "
                        "[-180, 180] (EKF2_MAG_DECL)")
    i, f = PARAM_INT32, PARAM_REAL32
    decl = ([] if mag_decl_deg is None else [
        Param("EKF2_MAG_DECL", round(mag_decl_deg, 2), f, "site magnetic declination, deg east "
              "(without GPS EKF2 cannot look it up; its heading is off by it otherwise)")])
    return [
        Param("EKF2_OF_CTRL", 1, i, "fuse optical flow (default 0 before v1.16)"),
        Param("EKF2_OF_QMIN", 1, i, "quality 0 = invalid, anything else may be fused"),
        Param("EKF2_OF_QMIN_GND", 0, i, "accept low quality on the ground"),
        Param("EKF2_OF_GYR_SRC", 0, i, "use the message's gyro fields (radar: 0.0)"),
        Param("EKF2_OF_N_MIN", 0.05, f, "flow noise at quality 255, rad/s (ego-motion: ~0.01 "
              "m/s per m of height)"),
        Param("EKF2_OF_N_MAX", 0.5, f, "flow noise at quality EKF2_OF_QMIN, rad/s (the agent "
              "sends the quality of its predicted noise between N_MIN and N_MAX)"),
        Param("EKF2_OF_DELAY", round(flow_delay_ms), f, "last chirp -> flow at PX4, ms (the "
              "message's integration time covers the chirps themselves)", True),
        Param("EKF2_RNG_DELAY", round(range_delay_ms), f, "middle of the newest frame -> range "
              "at PX4, ms", True),
        *decl,
        Param("EKF2_GPS_CTRL", 0, i, "no GNSS fusion"),
        Param("SYS_HAS_GPS", 0, i, "no GPS on this vehicle", True),
        Param("COM_ARM_WO_GPS", 1, i, "allow arming without GPS"),
        Param("EKF2_HGT_REF", 0, i, "baro height datum (range aids terrain/height)", True),
        Param("EKF2_RNG_CTRL", 1, i, "range fusion on (conditional)"),
        Param("SENS_FLOW_ROT", 0, i, "the agent already rotates flow into the body frame"),
        Param("SENS_FLOW_MINHGT", round(min_distance_m, 3), f, "radar minimum range, m"),
        Param("SENS_FLOW_MAXHGT", round(min(max(max_distance_m, 1.0), 100.0), 3), f,
              "radar maximum range, m"),
        Param("SENS_FLOW_MAXR", round(max(max_flow_rad_s, 1.0), 3), f, "largest flow we send"),
        Param("SENS_FLOW_SCALE", 1.0, f, "flow is already metric"),
        Param("SYS_HAS_NUM_OF", 1, i, "missing flow blocks arming"),
        Param("SYS_HAS_NUM_DIST", 1, i, "missing range blocks arming"),
        Param("COM_OF_LOSS_T", 1.0, f, "offboard setpoint stream timeout, s"),
        Param("COM_OBL_RC_ACT", 4, i, "offboard lost -> Land"),
        Param("NAV_RCL_ACT", 3, i, "RC lost -> Land (Return needs GPS)"),
        Param("NAV_DLL_ACT", 0, i, "the companion owns ground-station loss"),
        Param("MAV_FWDEXTSP", 1, i, "accept SET_POSITION_TARGET_* from the companion"),
    ]


def range_hold_s(profile: Profile) -> float:
    """How long the agent holds each range back (s): half the difference between the
    profile's ``range_span_ms`` and its own frame, so that a range reaches PX4 as long after
    the middle of its frame's chirps on every profile (40 Hz: 20.8 ms, 15 Hz: 0)."""
    return (profile.range_span_ms - profile.down.active_time_ms) / 2 * 1e-3


def recommended_for_profile(profile: Profile, latency_ms: float = LATENCY_MS,
                            mag_decl_deg: float | None = None) -> list[Param]:
    """:func:`recommended_params` for the radar's limits (:class:`FlowLimits`) and a profile.

    EKF2 places a flow sample at its arrival - EKF2_OF_DELAY - integration time / 2. The agent
    declares as integration time the span of the chirps its velocity came from (one frame,
    or the FIFO; ``DownUpdate.window_s``), so EKF2_OF_DELAY is the ``latency_ms`` from the
    last chirp alone, the same for every profile and velocity source. A range is placed at
    arrival - EKF2_RNG_DELAY and comes from the newest frame; the agent holds it back by
    :func:`range_hold_s`, so EKF2_RNG_DELAY is the latency plus half of the profile's
    ``range_span_ms``, the same for every shipped profile: a profile switch in flight
    (``profile auto``) keeps both delays right. What `batmobility px4 params` writes, and
    what the built-in simulated PX4 is given."""
    from onboard_agent.flight.flow import FlowLimits

    lim = FlowLimits()
    return recommended_params(lim.min_distance_m, lim.max_distance_m, lim.max_flow_rad_s,
                              latency_ms, latency_ms + profile.range_span_ms / 2,
                              mag_decl_deg)


SETUP_CHECKED = ("EKF2_OF_DELAY", "EKF2_RNG_DELAY", "EKF2_MAG_DECL")
"""What :func:`setup_problems` reads from PX4: the values a vehicle set up before these
recommendations (or by hand) most often has wrong, and which no arming check catches."""
DELAY_TOLERANCE_MS = 5.0


def setup_problems(client: ParamClient, profile: Profile) -> list[str]:
    """What on this PX4 differs from :func:`recommended_for_profile` for ``profile`` in the
    flow timing and heading (each with its fix); parameters PX4 does not answer are named."""
    want = {p.name: p.value for p in recommended_for_profile(profile)}
    out: list[str] = []
    for name in SETUP_CHECKED:
        try:
            got = client.read(name, timeout_s=1.0, retries=2)
        except UserError:
            out.append(f"PX4 did not answer {name}: check it by hand (docs/px4.md)")
            continue
        if name == "EKF2_MAG_DECL":
            if got == 0.0:
                out.append("EKF2_MAG_DECL is 0: without GPS EKF2 cannot look the declination "
                           "up, so its heading and position turn by the site's declination; "
                           "`batmobility px4 params --apply CONNECTION --mag-decl-deg D`")
        elif abs(got - want[name]) > DELAY_TOLERANCE_MS:
            side = "before" if got > want[name] else "after"
            out.append(f"{name} is {got:g} ms, the agent's timing needs {want[name]:g} ms: EKF2 "
                       f"places every sample {abs(got - want[name]):g} ms {side} its time; "
                       f"`batmobility px4 params --apply CONNECTION --profile {profile.name}`, "
                       "then reboot")
    return out


class ParamClient:
    """PARAM_SET / PARAM_REQUEST_READ with PARAM_VALUE confirmation over a link."""

    def __init__(self, link: MavLink) -> None:
        self.link = link
        self._values: dict[str, tuple[float, int]] = {}
        self._cv = threading.Condition()
        link.subscribe(self._on_message)

    def _on_message(self, m: Any) -> None:
        if m.get_type() != "PARAM_VALUE":
            return
        name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode()
        name = name.rstrip("\x00")
        with self._cv:
            self._values[name] = (decode_param(m.param_value, int(m.param_type)),
                                  int(m.param_type))
            self._cv.notify_all()

    def _await(self, name: str, timeout_s: float) -> tuple[float, int] | None:
        clock = self.link.clock
        end = clock.now() + timeout_s
        with self._cv:
            while name not in self._values:
                left = end - clock.now()
                if left <= 0:
                    return None
                clock.wait_cv(self._cv, min(left, 0.05))
            return self._values[name]

    def read(self, name: str, timeout_s: float = 1.0, retries: int = 3) -> float:
        """The parameter's current value; UserError when PX4 does not answer."""
        for _ in range(retries):
            with self._cv:
                self._values.pop(name, None)
            self.link.send(self.link.encoder.param_request_read_encode(
                self.link.target_system, self.link.target_component, name.encode(), -1))
            got = self._await(name, timeout_s)
            if got is not None:
                return got[0]
        raise UserError(f"parameter {name}: no PARAM_VALUE from PX4 after {retries} requests")

    def set(self, p: Param, timeout_s: float = 1.0, retries: int = 3) -> float:
        """Write ``p`` and return the value PX4 echoes; UserError if it differs or never comes."""
        for _ in range(retries):
            with self._cv:
                self._values.pop(p.name, None)
            self.link.send(self.link.encoder.param_set_encode(
                self.link.target_system, self.link.target_component, p.name.encode(),
                encode_param(p.value, p.ptype), p.ptype))
            got = self._await(p.name, timeout_s)
            if got is None:
                continue
            if not math.isclose(got[0], p.value, rel_tol=1e-6, abs_tol=1e-6):
                raise UserError(f"parameter {p.name}: set {p.shown}, PX4 kept {got[0]:g}")
            return got[0]
        raise UserError(f"parameter {p.name}: no PARAM_VALUE echo after {retries} PARAM_SETs")

    def save(self) -> None:
        """Ask PX4 to write its parameters to storage now (MAV_CMD_PREFLIGHT_STORAGE, param1
        1; PX4 refuses while armed); CommandFailed (a UserError) when it does not accept."""
        self.link.command(px4.CMD_PREFLIGHT_STORAGE, (1.0,), check=True,
                          what="saving the parameters (MAV_CMD_PREFLIGHT_STORAGE)")
