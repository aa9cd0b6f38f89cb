"""The simulated PX4's estimator: what EKF2 does with radar flow, radar range and its baro.

Not EKF2's mathematics, its observable behaviour (PX4 parameters in brackets):

- Horizontal velocity: EKF2's horizontal channel per axis (north, east) as a three-state
  Kalman filter, :class:`HorizontalAxis`: velocity, tilt (the gravity it projects into that
  axis) and accelerometer bias. The IMU prediction integrates the true acceleration + a
  constant accelerometer bias + white noise of ``accel_noise`` per sample (SIH's IMU), plus
  gravity through the tilt estimate's error, which random-walks with SIH's gyro noise
  (``gyro_noise`` per sample) and takes the filter's corrections. The covariance grows as
  EKF2's does at each EKF2_PREDICT_US step: (EKF2_ACC_NOISE x dt)^2 on velocity,
  (EKF2_GYR_NOISE x dt)^2 on tilt, (EKF2_ACC_B_NOISE x dt)^2 on the bias, with the tilt
  coupling g x dt. Flow (only flow while in the air: EKF2's gravity fusion stops while a
  horizontal aiding source is active) is shared between the three states by that
  covariance, so EKF2 explains part of every flow innovation as tilt or bias, and an error
  there keeps pushing the velocity estimate for seconds: the estimate's error is a slow
  random walk of a few mm/s, not the flow's white noise. Flow measures the body-frame
  velocity, so through a tilt error e it also reads -e x v_down (EKF2's flow Jacobian on
  the attitude): only while climbing or descending can flow tell tilt from bias, which is
  where EKF2 re-splits them (its take-off in SITL). On the ground (landed) EKF2's
  zero-velocity update (v = 0, sigma 0.2 m/s every 0.2 s) and gravity fusion (the
  accelerometer's horizontal reading, EKF2_GRAV_NOISE) align tilt against bias, and the
  reported velocity is zero. Flow noise comes from the quality as EKF2 maps it
  (EKF2_OF_N_MIN at 255, EKF2_OF_N_MAX at EKF2_OF_QMIN), innovations beyond EKF2_OF_GATE
  sigmas are rejected (after 1 s without fusion EKF2 resets to the flow instead), flow
  faster than SENS_FLOW_MAXR or outside SENS_FLOW_MINHGT..MAXHGT is not fused, quality
  below EKF2_OF_QMIN (on the ground EKF2_OF_QMIN_GND) is not fused.
- Delay: EKF2 fuses every measurement against the state at the time it says the measurement
  was taken: a flow sample at ``arrival - integration / 2 - EKF2_OF_DELAY``, a range at
  ``arrival - EKF2_RNG_DELAY``, each with the roll and pitch of that time (a range's tilt
  correction and a flow's rotation; until 2026-12-25 the attitude at arrival, which made a
  range held back longer read a later tilt). A delay set wrong against the real sensor
  latency costs accuracy, as on PX4. The horizontal filter runs, as EKF2's does, at a delayed
  horizon :data:`HORIZON_S` behind the IMU: each IMU sample and each flow sample waits in a
  buffer until the horizon reaches it. What PX4's controllers read is EKF2's output predictor
  (``OutputPredictor``): the IMU integrated up to now, pulled towards the delayed state by a
  complementary filter (velocity and position gains ``dt / EKF2_TAU_VEL`` and ``dt /
  EKF2_TAU_POS`` on the error at the horizon, plus 0.1 x gain^2 times its running sum,
  applied to the whole output history). In PX4 SITL's hovers that filter added 2-4 mm/s of
  slow velocity error on top of the delayed state's (docs/px4.md).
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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

HISTORY_S = 0.5  # buffered height, s: longer than any fusion delay (EKF2_DELAY_MAX)
# EKF2's fusion horizon behind the IMU, s: timestamp - timestamp_sample of
# estimator_states in PX4 SITL (EKF2_DELAY_MAX 200 ms, SIH's IMU at 250 Hz)
HORIZON_S = 0.152
G = 9.80665
ZVU_SIGMA_M_S = 0.2  # EKF2's zero-velocity update at rest once tilt-aligned (ZeroVelocityUpdate)
ZVU_PERIOD_S = 0.2


class HorizontalAxis:
    """One horizontal axis of EKF2: states velocity ``v`` (m/s), tilt ``tilt`` (rad, the
    attitude estimate's lean into this axis) and accelerometer bias ``bias`` (m/s^2), with
    their 3 x 3 covariance ``P``. ``tilt_err`` is the tilt estimate's true error (rad): it
    projects gravity into the velocity prediction exactly as a wrong attitude does in EKF2.
    """

    def __init__(self, tilt_var: float, bias_var: float, vel_var: float) -> None:
        self.v = 0.0
        self.tilt_err = 0.0
        self.bias = 0.0
        self.P = [[vel_var, 0.0, 0.0], [0.0, tilt_var, 0.0], [0.0, 0.0, bias_var]]

    def predict_state(self, accel_meas: float, dt: float) -> None:
        """Integrate the IMU: measured acceleration + gravity through the tilt error - bias."""
        self.v += (accel_meas + G * self.tilt_err - self.bias) * dt

    def predict_covariance(self, dt: float, q_vel: float, q_tilt: float, q_bias: float,
                           bias_cap: float) -> None:
        """P = F P F' + Q with F = [[1, g dt, -dt], [0, 1, 0], [0, 0, 1]] (EKF2's
        PredictCovariance restricted to these states); the bias noise is added only while
        its variance is below ``bias_cap`` (EKF2: the accelerometer noise variance)."""
        P = self.P
        a, b = G * dt, -dt
        r0 = [P[0][j] + a * P[1][j] + b * P[2][j] for j in range(3)]  # (F P) row 0
        n00 = r0[0] + a * r0[1] + b * r0[2]
        n01 = r0[1]
        n02 = r0[2]
        P[0][0], P[0][1], P[0][2] = n00 + q_vel, n01 + 0.0, n02
        P[1][0], P[2][0] = P[0][1], P[0][2]
        P[1][1] += q_tilt
        if P[2][2] < bias_cap:
            P[2][2] += q_bias

    def fuse(self, innovation: float, obs_var: float, h: tuple[float, float, float]) -> None:
        """Kalman update of (v, tilt, bias) for one scalar observation ``h . x``."""
        P = self.P
        ph = [sum(P[i][j] * h[j] for j in range(3)) for i in range(3)]
        s = sum(h[i] * ph[i] for i in range(3)) + obs_var
        k = [x / s for x in ph]
        self.v += k[0] * innovation
        self.tilt_err += k[1] * innovation
        self.bias += k[2] * innovation
        for i in range(3):
            for j in range(3):
                P[i][j] -= k[i] * ph[j]
        for i in range(3):
            for j in range(i):
                P[i][j] = P[j][i] = 0.5 * (P[i][j] + P[j][i])


@dataclass(frozen=True)
class FlowSample:
    """A flow measurement waiting for the fusion horizon: sample time ``t_s`` (s), the
    velocity it implies (north, east, m/s), its variance ((m/s)^2) and the vertical
    velocity at the sample (m/s, down positive)."""

    t_s: float
    north: float
    east: float
    var: float
    down: float = 0.0


def newest_at(history: Sequence[tuple[float, ...]], t: float) -> tuple[float, ...] | None:
    """The newest entry of a time-ordered ``history`` of (t, ...) rows at or before ``t``."""
    for entry in reversed(history):
        if entry[0] <= t:
            return entry
    return None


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
                 seed: int = 0, gyro_noise: float = 0.01) -> None:
        self.params = params
        self.bias = accel_bias_xy
        self.accel_noise = accel_noise
        self.gyro_noise = gyro_noise
        self.baro_offset_m = baro_offset_m
        self.baro_walk = baro_walk_m_per_sqrt_s
        self.rng = np.random.default_rng(seed)
        self.vn = self.ve = self.vd = 0.0
        self.pn = self.pe = 0.0
        # EKF2's initial uncertainties: EKF2_ANGERR_INIT 0.1 rad, EKF2_ABIAS_INIT 0.2 m/s^2;
        # the initial levelling explains the accelerometer's reading (incl. its bias)
        self.axes = (HorizontalAxis(0.1 ** 2, 0.2 ** 2, 0.25),
                     HorizontalAxis(0.1 ** 2, 0.2 ** 2, 0.25))
        for ax, b in zip(self.axes, accel_bias_xy, strict=True):
            ax.tilt_err = -b / G
        self._t_cov = 0.0
        self._t_zvu = -math.inf
        self.pd = baro_offset_m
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
        self._history: deque[tuple[float, float]] = deque()  # t, pd
        # the delayed horizon: IMU samples (t, dt, accel N/E, tilt increments N/E, landed)
        # and flow samples waiting for it, its time and NE position
        self._imu: deque[tuple[float, float, tuple[float, float], tuple[float, float],
                               bool]] = deque()
        self._flows: deque[FlowSample] = deque()
        self._t_d = 0.0
        self._p_d = [0.0, 0.0]
        # the output predictor's history (t, vn, ve, pn, pe) stored minus ``_offset``,
        # the sum of the corrections applied to the whole history, and its error sums
        self._out: deque[tuple[float, float, float, float, float]] = deque()
        self._offset = [0.0, 0.0, 0.0, 0.0]
        self._err_sum = [0.0, 0.0, 0.0, 0.0]

    def p(self, name: str) -> float:
        return self.params[name][0]

    @property
    def p_var(self) -> float:
        """Horizontal velocity variance, (m/s)^2 (the mean of the two axes)."""
        return 0.5 * (self.axes[0].P[0][0] + self.axes[1].P[0][0])

    # ---- queries ------------------------------------------------------------------------
    @property
    def dist_bottom(self) -> float:
        """Distance from the vehicle to the ground (m), NaN when not valid."""
        return self.terrain_z - self.pd if self.dist_bottom_valid_at(self._t) else math.nan

    def dist_bottom_valid_at(self, t: float) -> bool:
        return math.isfinite(self.terrain_z) and t - self.t_range < 1.0

    def _pd_at(self, t: float) -> float:
        """Buffered local z (m) at time ``t`` (the oldest kept when ``t`` is older)."""
        entry = newest_at(self._history, t)
        if entry is None:
            return self._history[0][1] if self._history else self.pd
        return entry[1]

    # ---- prediction ---------------------------------------------------------------------
    def predict(self, t: float, dt: float, accel: tuple[float, float, float],
                true_pd: float, landed: bool) -> None:
        """Advance to ``t`` with the true NED acceleration (m/s^2) and true z (m): the IMU
        sample joins the buffer, the output predictor integrates it, and the delayed
        horizon advances to ``t - HORIZON_S``."""
        self._t = t
        noise = self.rng.standard_normal(5)
        an, ae, nd = self.accel_noise * noise[:3]
        meas = (accel[0] + self.bias[0] + an, accel[1] + self.bias[1] + ae)
        tilt = (self.gyro_noise * float(noise[3]) * dt, self.gyro_noise * float(noise[4]) * dt)
        self._imu.append((t, dt, meas, tilt, landed))
        if landed:
            self.vn = self.ve = self.vd = 0.0
        else:  # the IMU corrected by EKF2's bias estimate, rotated by its attitude
            self.vn += (meas[0] + G * self.axes[0].tilt_err - self.axes[0].bias) * dt
            self.ve += (meas[1] + G * self.axes[1].tilt_err - self.axes[1].bias) * dt
            self.vd += (accel[2] + nd) * dt
        self.pn += self.vn * dt
        self.pe += self.ve * dt
        o = self._offset
        self._out.append((t, self.vn - o[0], self.ve - o[1], self.pn - o[2], self.pe - o[3]))
        while self._imu and self._imu[0][0] <= t - HORIZON_S:
            self._advance(*self._imu.popleft())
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
        self._history.append((t, self.pd))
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

    def _advance(self, ts: float, dt: float, meas: tuple[float, float],
                 tilt: tuple[float, float], landed: bool) -> None:
        """Move the delayed horizon to ``ts`` with one buffered IMU sample: fuse the flow
        samples it has reached, predict, and at each EKF2_PREDICT_US step grow the
        covariance, fuse gravity and zero velocity on the ground and correct the output."""
        while self._flows and self._flows[0].t_s <= ts:
            self._fuse_flow(self._flows.popleft())
        self._t_d = ts
        while len(self._out) > 1 and self._out[1][0] <= ts:  # the output history at ts first
            self._out.popleft()
        for k, ax in enumerate(self.axes):
            ax.tilt_err += tilt[k]  # SIH's gyro noise
            ax.predict_state(meas[k], 0.0 if landed else dt)
            self._p_d[k] += (0.0 if landed else ax.v) * dt
        ekf_dt = self.p("EKF2_PREDICT_US") * 1e-6
        if ts - self._t_cov >= ekf_dt:
            self._t_cov = ts
            q_vel = (self.p("EKF2_ACC_NOISE") * ekf_dt) ** 2
            q_tilt = (self.p("EKF2_GYR_NOISE") * ekf_dt) ** 2
            q_bias = (self.p("EKF2_ACC_B_NOISE") * ekf_dt) ** 2
            cap = self.p("EKF2_ACC_NOISE") ** 2
            for ax, b_true in zip(self.axes, self.bias, strict=True):
                ax.predict_covariance(ekf_dt, q_vel, q_tilt, q_bias, cap)
                if landed:  # gravity fusion: the accelerometer's horizontal reading explained
                    grav = (G * self.p("EKF2_GRAV_NOISE")) ** 2
                    ax.fuse(-(b_true + G * ax.tilt_err - ax.bias), grav, (0.0, G, -1.0))
            if landed and ts - self._t_zvu >= ZVU_PERIOD_S:  # EKF2's zero-velocity update
                self._t_zvu = ts
                for ax in self.axes:
                    ax.fuse(-ax.v, ZVU_SIGMA_M_S ** 2, (1.0, 0.0, 0.0))
            self._correct_output(ekf_dt)

    def _correct_output(self, ekf_dt: float) -> None:
        """EKF2's OutputPredictor::correctOutputStates for the horizontal velocity and
        position: the error between the delayed state and the output history at the
        horizon, through the complementary filter, added to the whole history."""
        _, vn, ve, pn, pe = self._out[0] if self._out else (0.0, self.vn, self.ve, self.pn,
                                                           self.pe)
        o = self._offset
        err = (self.axes[0].v - (vn + o[0]), self.axes[1].v - (ve + o[1]),
               self._p_d[0] - (pn + o[2]), self._p_d[1] - (pe + o[3]))
        gv = ekf_dt / min(max(self.p("EKF2_TAU_VEL"), ekf_dt), 10.0)
        gp = ekf_dt / min(max(self.p("EKF2_TAU_POS"), ekf_dt), 10.0)
        corr = []
        for k in range(4):
            self._err_sum[k] += err[k]
            g = gv if k < 2 else gp
            corr.append(err[k] * g + self._err_sum[k] * g * g * 0.1)
            o[k] += corr[k]
        self.vn += corr[0]
        self.ve += corr[1]
        self.pn += corr[2]
        self.pe += corr[3]

    def _fuse_flow(self, f: FlowSample) -> None:
        """Fuse one buffered flow sample at the horizon (gate, or reset after 1 s without
        fusion); a reset moves the output predictor by the same step, as EKF2's does."""
        # flow measures the body-frame velocity; through EKF2's attitude a tilt error e reads
        # the vertical velocity as -e x v_down horizontally, so a climb or descent observes
        # the tilt apart from the accelerometer bias (EKF2's flow Jacobian on the attitude)
        inn = tuple(mv - ax.tilt_err * f.down - ax.v
                    for ax, mv in zip(self.axes, (f.north, f.east), strict=True))
        gate = self.p("EKF2_OF_GATE")
        if any(i * i > gate * gate * (ax.P[0][0] + f.var)
               for i, ax in zip(inn, self.axes, strict=True)):
            if self._t - self.t_flow_fused < 1.0:
                return  # gated
            for k, (ax, i) in enumerate(zip(self.axes, inn, strict=True)):
                self._offset[k] += i  # reset the velocity to the flow
                ax.v += i
                ax.P[0][0], ax.P[0][1], ax.P[0][2] = f.var, 0.0, 0.0
                ax.P[1][0] = ax.P[2][0] = 0.0
            self.vn += inn[0]
            self.ve += inn[1]
            inn = (0.0, 0.0)
        for ax, i in zip(self.axes, inn, strict=True):
            ax.fuse(i, f.var, (1.0, f.down, 0.0))
        self.t_flow_fused = self._t

    def _fresh_range(self, t: float) -> bool:
        return t - self.t_range < 1.0

    # ---- measurements -------------------------------------------------------------------
    def range(self, m: Any, t: float, att: Attitude) -> None:
        """DISTANCE_SENSOR (cm) arrived at ``t``: a valid downward range feeds the terrain
        (``att``: the attitude at ``t - EKF2_RNG_DELAY``, when EKF2 says it was taken)."""
        cur, lo, hi = m.current_distance / 100.0, m.min_distance / 100.0, m.max_distance / 100.0
        if not lo <= cur <= hi or getattr(m, "signal_quality", 0) == 1:
            return
        if self.p("EKF2_RNG_CTRL") < 1:
            return
        pd_then = self._pd_at(t - self.p("EKF2_RNG_DELAY") * 1e-3)
        hagl = cur * att.tilt_cos
        ground = pd_then + hagl
        if not math.isfinite(self.terrain_z) or t - self.t_range > 1.0:
            self.terrain_z = ground
        else:
            self.terrain_z += 0.3 * (ground - self.terrain_z)
        self.hagl_m, self.t_range, self.range_seen = hagl, t, True

    def flow(self, m: Any, t: float, att: Attitude, landed: bool) -> bool:
        """OPTICAL_FLOW_RAD arrived at ``t`` (``att``: the attitude at the sample's time);
        True when it was buffered for fusion at the horizon (:meth:`_fuse_flow`)."""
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
        t_s = t - dt / 2 - self.p("EKF2_OF_DELAY") * 1e-3
        if self._flows and t_s < self._flows[-1].t_s:
            return False  # older than one already buffered (EKF2's ring buffer)
        self._flows.append(FlowSample(t_s, mn, me, sigma_v * sigma_v, self.vd))
        return True
