"""Agent state -> protocol messages for the ground station, rate limited per stream.

The downward thread calls :meth:`StationTelemetry.down` after each update, the forward one
:meth:`StationTelemetry.front`, the housekeeping thread :func:`vehicle_state`,
:func:`estimate_pose` and :func:`counters`. Each stream passes one item per ``1 / rate`` s
(:class:`RateGate`; rates from :class:`~onboard_agent.runtime.config.TelemetryRates`); values
are clipped to the protocol's bounds (non-finite -> 0 or None).
"""

from __future__ import annotations

import math
import time
from typing import Protocol

import numpy as np
from pydantic import BaseModel

from onboard_agent import protocol as proto
from onboard_agent.dsp.flow_quality import HeatmapAxes
from onboard_agent.flight.avoidance import Decision
from onboard_agent.flight.offboard import Setpoint
from onboard_agent.flight.px4 import EST_POS_HORIZ_REL, EST_POS_VERT_ABS, EST_POS_VERT_AGL
from onboard_agent.flight.telemetry import VehicleState
from onboard_agent.heatmap_frame import Heatmap, HeatmapKind, quantize
from onboard_agent.runtime.config import TelemetryRates
from onboard_agent.runtime.pipeline import DownUpdate, FrontUpdate

EST_POS_HORIZ_ABS = 16  # ESTIMATOR_STATUS_FLAGS: absolute horizontal position (GPS)


class Sink(Protocol):
    """Where telemetry goes (the station link's non-blocking queue)."""

    def send(self, item: BaseModel | Heatmap) -> bool: ...


class RangeAxes(Protocol):
    """The forward DSP's map axes."""

    ranges_m: np.ndarray
    angles_deg: np.ndarray


class RateGate:
    """Lets one item per ``1 / rate_hz`` seconds through (per stream)."""

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self.next = 0.0

    def ready(self, now: float) -> bool:
        if now < self.next:
            return False
        self.next = max(self.next + self.period, now)
        return True


class StationTelemetry:
    """The rate-limited pipeline streams: flow, heatmaps, timings, obstacles."""

    def __init__(self, rates: TelemetryRates) -> None:
        self.gates = {
            "flow": RateGate(rates.flow_hz),
            "heatmap": RateGate(rates.heatmap_hz),
            "obstacles": RateGate(rates.obstacles_hz),
            "front_heatmap": RateGate(rates.heatmap_hz),
            "timings": RateGate(rates.timings_hz),
        }

    def down(self, gs: Sink, up: DownUpdate, axes: HeatmapAxes, t_sent: float) -> None:
        """Flow, the X/Y heatmaps and the stage timings of one downward update."""
        now = time.monotonic()
        t = time.time()
        if self.gates["flow"].ready(now):
            alt = up.altitude if math.isfinite(up.altitude) else 0.0
            gs.send(proto.Flow(t=t, frame=up.frame, vx=clip(up.vx, 50), vy=clip(up.vy, 50),
                               flow_x=clip(up.flow_x, 100), flow_y=clip(up.flow_y, 100),
                               altitude=min(max(alt, 0.0), 100.0), quality=up.quality))
        if up.heatmap is not None and self.gates["heatmap"].ready(now):
            rows = (float(axes.v_r_m_s[0]), float(axes.v_r_m_s[-1]))
            cols = (float(np.rad2deg(axes.theta_rad[0])), float(np.rad2deg(axes.theta_rad[-1])))
            for kind, ch in ((HeatmapKind.DOWN_X, 0), (HeatmapKind.DOWN_Y, 1)):
                px = quantize(up.heatmap[ch], 0.0, 1.0)
                gs.send(Heatmap(kind, up.frame, t, px, (0.0, 1.0), rows, cols))
        if self.gates["timings"].ready(now):
            s = up.stages
            stages = {k: (s[k] - s["frame"]) * 1e3 for k in s if k != "frame"}
            stages["total"] = (t_sent - s["frame"]) * 1e3
            gs.send(proto.Timings(t=t, pipeline="down", frame=up.frame, stages_ms={
                k: min(max(v, 0.0), 10_000) for k, v in stages.items()}))

    def front(self, gs: Sink, up: FrontUpdate, d: RangeAxes) -> None:
        """Obstacle probabilities and the range-angle heatmap of one forward update."""
        now, t = time.monotonic(), time.time()
        if self.gates["obstacles"].ready(now):
            gs.send(proto.Obstacles(t=t, frame=up.frame, p_left=up.p_left,
                                    p_center=up.p_center, p_right=up.p_right))
        if up.power is not None and self.gates["front_heatmap"].ready(now):
            lo = float(np.percentile(up.power, 5))
            hi = max(float(up.power.max()), lo + 1e-3)
            px = quantize(up.power, lo, hi)
            gs.send(Heatmap(HeatmapKind.FRONT, up.frame, t, px, (lo, hi),
                                  (float(d.ranges_m[0]), float(d.ranges_m[-1])),
                                  (float(d.angles_deg[0]), float(d.angles_deg[-1]))))


def vehicle_state(s: VehicleState, px4_age_s: float, down_age_s: float, front_age_s: float,
                  profile: str, recording: bool, profile_modified: bool = False,
                  profile_mode: str = "manual", profile_reason: str = "") -> proto.VehicleState:
    """PX4's state, the estimator's aiding sources and the link ages as the station sees them."""
    f = s.estimator_flags
    aiding = proto.Aiding(flow=bool(f & EST_POS_HORIZ_REL) and not f & EST_POS_HORIZ_ABS,
                          range=bool(f & EST_POS_VERT_AGL), baro=bool(f & EST_POS_VERT_ABS),
                          gps=bool(f & EST_POS_HORIZ_ABS))
    link = proto.Link(px4_age_s=age(px4_age_s), down_radar_age_s=age(down_age_s),
                      front_radar_age_s=age(front_age_s))
    battery = None
    v = s.battery_voltage_v
    if math.isfinite(v) and v >= 0:
        pct = s.battery_remaining_pct
        battery = proto.Battery(voltage_v=min(v, 100.0),
                                remaining=pct / 100 if 0 <= pct <= 100 else None)
    return proto.VehicleState(t=time.time(), mode=s.mode_name[:40], armed=bool(s.armed),
                              aiding=aiding, battery=battery, link=link, profile=profile,
                              profile_modified=profile_modified,
                              profile_mode=profile_mode,  # type: ignore[arg-type]
                              profile_reason=profile_reason[:500], recording=recording)


def estimate_pose(s: VehicleState) -> proto.Pose | None:
    """PX4's position estimate as a pose (its attitude from ATTITUDE); None before the first
    one."""
    if not math.isfinite(s.t_position):
        return None
    return proto.Pose(t=time.time(), source="estimate", position=(s.x, s.y, s.z),
                      q_wxyz=euler_quaternion(s.roll, s.pitch, s.yaw))


def avoidance(decision: Decision | None, sent: Setpoint | None, memory: np.ndarray
              ) -> proto.Avoidance:
    """The newest decision (``none`` before the first), the setpoint last sent to PX4 (zeros
    before the first) and the remembered points ((K, 2) north, east m; the newest
    :data:`proto.MEMORY_POINTS_MAX` cells)."""
    sp = sent or Setpoint()
    pts = np.asarray(memory, dtype=np.float64).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts) & (np.abs(pts) <= 1e4), axis=1)][-proto.MEMORY_POINTS_MAX:]
    reason = ""
    if decision is not None:
        blocked = [n for n, b in zip(("left", "center", "right"), decision.blocked,
                                     strict=True) if b]
        reason = f"blocked: {', '.join(blocked) or 'none'}"
    return proto.Avoidance(t=time.time(), action=decision.action if decision else "none",
                           vx=clip(sp.vx, 20), vy=clip(sp.vy, 20), vz=clip(sp.vz, 20),
                           yaw_rate=clip(sp.yaw_rate, 10), reason=reason,
                           memory=[(float(n), float(e)) for n, e in pts])


def counters(values: dict[str, int]) -> proto.Counters:
    return proto.Counters(t=time.time(), values=values)


def euler_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Body -> NED quaternion (w, x, y, z) of ZYX Euler angles (rad; MAVLink ATTITUDE's)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def clip(v: float, limit: float) -> float:
    return 0.0 if not math.isfinite(v) else min(max(v, -limit), limit)


def age(seconds: float) -> float | None:
    return None if not math.isfinite(seconds) or seconds < 0 else min(seconds, 1e6)
