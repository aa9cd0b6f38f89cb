"""The simulated PX4's estimator: what EKF2 does with radar flow, radar range and its baro.

Not EKF2's mathematics, its observable behaviour (PX4 parameters in brackets):

- Horizontal velocity: IMU prediction (true acceleration + a constant accelerometer bias +
  white noise of ``accel_noise`` per sample, as SIH's IMU; variance growing with
  EKF2_ACC_NOISE squared per second), corrected by optical flow with a per-axis Kalman
  gain. Flow noise comes from the quality as EKF2 maps it (EKF2_OF_N_MIN at 255,
  EKF2_OF_N_MAX at EKF2_OF_QMIN), innovations beyond EKF2_OF_GATE sigmas are rejected (after
  1 s without fusion EKF2 resets to the flow instead), flow faster than SENS_FLOW_MAXR or
  outside SENS_FLOW_MINHGT..MAXHGT is not fused, quality below EKF2_OF_QMIN (on the ground
  EKF2_OF_QMIN_GND) is not fused.
- Delay: EKF2 fuses every measurement against the state at the time it says the
  measurement was taken: a flow sample at ``arrival - integration / 2 - EKF2_OF_DELAY``, a
  range at ``arrival - EKF2_RNG_DELAY``. The innovation is formed against the buffered state
  of that time and the correction is applied to the current state (EKF2's output
  predictor). A delay set wrong against the real sensor latency costs accuracy, as on PX4.
- Height: the local z follows the barometer (EKF2_HGT_REF = 0), which reads the true height
  plus ``baro_offset_m`` (PX4 SITL rests at z = -0.10 m: its origin is not the ground) plus
  a slow random walk; with EKF2_HGT_REF = 2 it follows the range (ground at z = 0). The
  distance to the ground (dist_bottom) comes from the terrain estimate ``terrain_z``, fed by
  each valid range (tilt-corrected); it is valid for 1 s after the last range.
- Validity: horizontal velocity and position are valid from > 10 flow samples with a range
  (or on the ground) until flow has not been fused for EKF2_NOAID_TOUT. While the land
  detector says landed, the velocity is zero (EKF2's zero-velocity and fake-position
  fusion) and the estimate stays valid while flow messages arrive.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

HISTORY_S = 0.5  # buffered state, s: longer than any fusion delay (EKF2_DELAY_MAX)


@dataclass(frozen=True)
class Attitude:
    """Roll, pitch, yaw (rad) of the vehicle when a measurement arrives."""

    roll: float
    pitch: float
    yaw: float

    @property
    def tilt_cos(self) -> float:
        return max(math.cos(self.roll) * math.cos(self.pitch), 0.2)


class Estimator:
    """EKF2's behaviour over flow, range and baro (module doc). Times are sim seconds."""

    def __init__(self, params: dict[str, tuple[float, int]], accel_bias_xy: tuple[float, float],
                 accel_noise: float, baro_offset_m: float, baro_walk_m_per_sqrt_s: float,
                 seed: int = 0) -> None:
        self.params = params
        self.bias = accel_bias_xy
        self.accel_noise = accel_noise
        self.baro_offset_m = baro_offset_m
        self.baro_walk = baro_walk_m_per_sqrt_s
        self.rng = np.random.default_rng(seed)
        self.vn = self.ve = self.vd = 0.0
        self.pn = self.pe = 0.0
        self.pd = baro_offset_m
        self.p_var = 1.0  # horizontal velocity variance, (m/s)^2
        self.flow_samples = 0
        self.t_flow_msg = -math.inf
        self.t_flow_fused = -math.inf
        self.t_range = -math.inf
        self.hagl_m = math.nan  # last valid range, tilt-corrected, m
        self._t = 0.0
        self.terrain_z = math.nan  # local z of the ground, m
        self.range_seen = False
        self.started = False
        self.valid = False
        self._baro_drift = 0.0
        self._history: deque[tuple[float, float, float, float]] = deque()  # t, vn, ve, pd

    def p(self, name: str) -> float:
        return self.params[name][0]

    # ---- queries ------------------------------------------------------------------------
    @property
    def dist_bottom(self) -> float:
        """Distance from the vehicle to the ground (m), NaN when not valid."""
        return self.terrain_z - self.pd if self.dist_bottom_valid_at(self._t) else math.nan

    def dist_bottom_valid_at(self, t: float) -> bool:
        return math.isfinite(self.terrain_z) and t - self.t_range < 1.0

    def _at(self, t: float) -> tuple[float, float, float]:
        """Buffered (vn, ve, pd) at time ``t`` (the oldest kept when ``t`` is older)."""
        best = self._history[0] if self._history else (t, self.vn, self.ve, self.pd)
        for entry in reversed(self._history):
            if entry[0] <= t:
                best = entry
                break
        return best[1], best[2], best[3]

    # ---- prediction ---------------------------------------------------------------------
    def predict(self, t: float, dt: float, accel: tuple[float, float, float],
                true_pd: float, landed: bool) -> None:
        """Advance to ``t`` with the true NED acceleration (m/s^2) and true z (m)."""
        self._t = t
        bn, be = self.bias
        if landed:
            self.vn = self.ve = self.vd = 0.0  # zero-velocity / fake-position fusion
            self.p_var = min(self.p_var, 0.01)
        else:
            nn, ne, nd = self.accel_noise * self.rng.standard_normal(3)
            self.vn += (accel[0] + bn + nn) * dt
            self.ve += (accel[1] + be + ne) * dt
            self.vd += (accel[2] + nd) * dt
            self.p_var += self.p("EKF2_ACC_NOISE") ** 2 * dt
        self.pn += self.vn * dt
        self.pe += self.ve * dt
        self.pd += self.vd * dt
        self._baro_drift += self.baro_walk * math.sqrt(dt) * float(self.rng.standard_normal())
        if self.p("EKF2_HGT_REF") == 2:
            height_ref = -self.hagl_m if self._fresh_range(t) else math.nan
        else:
            height_ref = true_pd + self.baro_offset_m + self._baro_drift
        if math.isfinite(height_ref):
            err = height_ref - self.pd  # observer poles at -4, -4 rad/s
            self.pd += 8.0 * err * dt
            self.vd += 16.0 * err * dt
        if landed and self.p("EKF2_HGT_REF") == 2:
            self.pd = 0.0
        self._history.append((t, self.vn, self.ve, self.pd))
        while self._history and self._history[0][0] < t - HISTORY_S:
            self._history.popleft()
        range_ok = self._fresh_range(t) or landed
        if (not self.started and self.flow_samples > 10 and range_ok
                and t - self.t_flow_msg < 1.0):
            self.started = True
            self.t_flow_fused = max(self.t_flow_fused, t)
        if landed and t - self.t_flow_msg < 1.0:
            self.t_flow_fused = t
        self.valid = self.started and t - self.t_flow_fused < self.p("EKF2_NOAID_TOUT") * 1e-6

    def _fresh_range(self, t: float) -> bool:
        return t - self.t_range < 1.0

    # ---- measurements -------------------------------------------------------------------
    def range(self, m: Any, t: float, att: Attitude) -> None:
        """DISTANCE_SENSOR (cm) arrived at ``t``: a valid downward range feeds the terrain."""
        cur, lo, hi = m.current_distance / 100.0, m.min_distance / 100.0, m.max_distance / 100.0
        if not lo <= cur <= hi or getattr(m, "signal_quality", 0) == 1:
            return
        if self.p("EKF2_RNG_CTRL") < 1:
            return
        _, _, pd_then = self._at(t - self.p("EKF2_RNG_DELAY") * 1e-3)
        hagl = cur * att.tilt_cos
        ground = pd_then + hagl
        if not math.isfinite(self.terrain_z) or t - self.t_range > 1.0:
            self.terrain_z = ground
        else:
            self.terrain_z += 0.3 * (ground - self.terrain_z)
        self.hagl_m, self.t_range, self.range_seen = hagl, t, True

    def flow(self, m: Any, t: float, att: Attitude, landed: bool) -> bool:
        """OPTICAL_FLOW_RAD arrived at ``t``; True when it was fused."""
        self.t_flow_msg = t
        self.flow_samples += 1
        dt = int(m.integration_time_us) * 1e-6
        if not 0 < dt < 1.0:
            return False
        qmin = self.p("EKF2_OF_QMIN_GND" if landed else "EKF2_OF_QMIN")
        if self.p("EKF2_OF_CTRL") < 1 or m.quality < max(qmin, 1):
            return False
        if not all(math.isfinite(g) for g in (m.integrated_xgyro, m.integrated_ygyro)):
            gx = gy = 0.0  # PX4 would subtract its own gyro; the sim's body rates are ~0
        else:
            gx, gy = m.integrated_xgyro, m.integrated_ygyro
        rate_x = (m.integrated_x - gx) / dt
        rate_y = (m.integrated_y - gy) / dt
        if max(abs(rate_x), abs(rate_y)) > self.p("SENS_FLOW_MAXR"):
            return False
        if self.dist_bottom_valid_at(t):
            hagl = self.terrain_z - self.pd
        elif math.isfinite(m.distance) and m.distance >= 0:
            hagl = m.distance * att.tilt_cos  # the flow message's own distance
        else:
            return False
        if not self.p("SENS_FLOW_MINHGT") <= hagl <= self.p("SENS_FLOW_MAXHGT"):
            return False
        r = hagl / att.tilt_cos
        fwd, right = rate_y * r, -rate_x * r
        c, s = math.cos(att.yaw), math.sin(att.yaw)
        mn, me = c * fwd - s * right, s * fwd + c * right
        n_min, n_max = self.p("EKF2_OF_N_MIN"), self.p("EKF2_OF_N_MAX")
        w = min(max((m.quality - qmin) / max(255 - qmin, 1), 0.0), 1.0)
        sigma_v = (n_max + (n_min - n_max) * w) * r
        s_var = self.p_var + sigma_v * sigma_v
        vn_then, ve_then, _ = self._at(t - dt / 2 - self.p("EKF2_OF_DELAY") * 1e-3)
        inn_n, inn_e = mn - vn_then, me - ve_then
        gate = self.p("EKF2_OF_GATE")
        if max(inn_n * inn_n, inn_e * inn_e) > gate * gate * s_var:
            if t - self.t_flow_fused < 1.0:
                return False  # gated
            inn_n, inn_e = mn - self.vn, me - self.ve  # reset to the flow
        k = self.p_var / s_var
        self.vn += k * inn_n
        self.ve += k * inn_e
        self.p_var *= 1.0 - k
        self.t_flow_fused = t
        return True
