"""The simulated PX4's controller and physics: velocity setpoint per mode, PX4's horizontal
velocity PID on the estimate, the take-off ramp and vertical thrust loop, attitude lag, SIH's
linear drag, yaw, the floor; each step feeds the estimator and the land detector and
publishes the truth."""

from __future__ import annotations

import math

from onboard_agent.flight import px4
from onboard_agent.sim.px4.land import G, LandInputs
from onboard_agent.sim.px4.state import VehicleState


class Dynamics(VehicleState):
    """One physics step of ``dt`` seconds (:meth:`_step`)."""

    def _target(self) -> tuple[float, float, float, float, bool]:
        """Velocity setpoint (NED, m/s), yaw rate, and whether horizontal control is on."""
        if self.mode == px4.OFFBOARD:
            return (*self._sp, True)
        if self.mode == px4.LAND:
            speed = self.param("MPC_LAND_SPEED")
            dist = self.est.dist_bottom
            low = not math.isfinite(dist) or dist <= 1.0
            # blind land: no valid local position, so no horizontal control (PX4's Descend)
            return 0.0, 0.0, min(speed, 0.4) if low else speed, 0.0, self.est.valid
        return 0.0, 0.0, 0.0, 0.0, True

    def _horizontal(self, tn: float, te: float, dt: float) -> tuple[float, float]:
        """PX4's velocity PID (acceleration units) on the estimated NE velocity, m/s^2."""
        e = self.est
        p, i, d = (self.param(f"MPC_XY_VEL_{k}_ACC") for k in "PID")
        err = (tn - e.vn, te - e.ve)
        dv = ((e.vn - self._v_prev[0]) / dt, (e.ve - self._v_prev[1]) / dt)
        self._v_prev = (e.vn, e.ve)
        acc = []
        for k in range(2):
            self._v_int[k] = max(-2.0, min(2.0, self._v_int[k] + i * err[k] * dt))
            acc.append(p * err[k] + self._v_int[k] - d * dv[k])
        h, most = math.hypot(*acc), self.param("MPC_ACC_HOR")
        if h > most:
            acc = [a * most / h for a in acc]
        return acc[0], acc[1]

    def _jitter(self, dt: float) -> tuple[float, float]:
        """The attitude's wander about the lean the velocity loop asks (rad, N and E): an
        Ornstein-Uhlenbeck process of rms ``tilt_jitter_mrad`` and correlation time
        ``tilt_jitter_tau_s``. The IMU feels it; the controller only sees it through EKF2."""
        cfg = self.config
        if cfg.tilt_jitter_mrad <= 0.0:
            return 0.0, 0.0
        decay = math.exp(-dt / cfg.tilt_jitter_tau_s)
        kick = cfg.tilt_jitter_mrad * 1e-3 * math.sqrt(1.0 - decay * decay)
        w = self._jitter_rng.standard_normal(2)
        self.tilt_jitter = [decay * self.tilt_jitter[0] + kick * float(w[0]),
                            decay * self.tilt_jitter[1] + kick * float(w[1])]
        return self.tilt_jitter[0], self.tilt_jitter[1]

    def _tilt_error_flown(self) -> tuple[float, float]:
        """The lean (rad, true N and E) that EKF2's tilt error makes the attitude loop fly:
        PX4 levels the *estimated* attitude, so a tilt estimate off by ``tilt_err`` tilts
        the vehicle by ``-tilt_err``. EKF2's velocity does not see it (the IMU's reading
        through the wrong attitude cancels it); the vehicle accelerates until the velocity
        loop's integrator or the flow catches it. SITL: after take-off EKF2 carried a tilt
        error of ~2 mrad against an accelerometer bias estimate of ~18 mm/s^2 (docs/px4.md)."""
        n, e = (-ax.tilt_err for ax in self.est.axes)
        self.tilt_flown = list(self._to_estimate_frame(n, e, -1.0))
        return self.tilt_flown[0], self.tilt_flown[1]

    def _step(self, dt: float) -> None:
        e = self.est
        cfg = self.config
        descent_sp = math.nan
        if self.armed:
            tn, te, td, trate, horizontal = self._target()
            descent_sp = td
            if self.on_floor:  # PX4's anti-windup: no integration against the floor
                self._v_int = [0.0, 0.0]
                if not self._took_off:
                    self._vthrust.reset()
            ax, ay = self._horizontal(tn, te, dt) if horizontal else (0.0, 0.0)
            ax, ay = self._to_estimate_frame(ax, ay, -1.0)  # commanded in EKF2's frame
            spooled = self._t - self._t_armed >= self.param("COM_SPOOLUP_TIME")
            if self._ramp > 0.0 or (not self._took_off and spooled and td < 0):  # PX4's ramp
                self._ramp = min(1.0, self._ramp + dt / max(self.param("MPC_TKO_RAMP_T"), dt))
            if self._ramp < 1.0:
                v0 = -G / self.param("MPC_Z_VEL_P_ACC")  # upward limit at the ramp's start
                td = max(td, -(v0 + self._ramp * (max(-td, 0.0) - v0)))
            idle = (not self._took_off and self._ramp == 0.0) or (
                self._took_off and self.land.ground_contact.state)
            if idle:  # PX4: no thrust before take-off or once ground contact is detected
                self.thrust = self.param("MPC_THR_MIN")
                self._vthrust.reset()
            else:
                self.thrust = self._vthrust.thrust(td, e.vd, dt)
            az = self._vthrust.accel_down(self.thrust)
            self.yaw_rate += (trate - self.yaw_rate) * min(1.0, dt / cfg.yaw_tau_s)
        else:
            self.thrust = 0.0
            ax = ay = 0.0
            az = G if not self.on_floor else 0.0
            self.yaw_rate = 0.0
        if self.on_floor and az >= 0:  # resting on the floor (within the contact band)
            ax = ay = az = 0.0
            self.v = [0.0, 0.0, 0.0]
            self.p[2] = 0.0
            self.yaw_rate = 0.0
        if not self.on_floor:  # the thrust vector tilts with the attitude loop's lag
            lag = min(1.0, dt * self.param("MC_ROLL_P"))
            ax = self.a_thrust[0] + (ax - self.a_thrust[0]) * lag
            ay = self.a_thrust[1] + (ay - self.a_thrust[1]) * lag
            self.a_thrust = [ax, ay]
            jn, je = self._jitter(dt)
            en, ee = self._tilt_error_flown()
            ax, ay = ax + G * (jn + en), ay + G * (je + ee)
        else:
            self.a_thrust = [ax, ay]
            self.tilt_jitter = [0.0, 0.0]
            self.tilt_flown = [0.0, 0.0]
        kd = cfg.drag_per_s if not self.on_floor else 0.0  # SIH's linear drag
        self.a = [ax - kd * self.v[0], ay - kd * self.v[1], az - kd * self.v[2]]
        for i in range(3):
            self.v[i] += self.a[i] * dt
            self.p[i] += self.v[i] * dt
        self.yaw = math.atan2(math.sin(self.yaw + self.yaw_rate * dt),
                              math.cos(self.yaw + self.yaw_rate * dt))
        if not self.on_floor:  # EKF2 learns its magnetometer's biases as the vehicle turns
            self.heading_offset *= math.exp(-abs(self.yaw_rate) * dt / cfg.heading_converge_rad)
        if self.p[2] >= 0.0:  # floor contact
            self.p[2] = 0.0
            if self.v[2] > 0 or not self.on_floor:
                self.v = [0.0, 0.0, 0.0]
            self.on_floor = True
        elif self.p[2] < -0.005:
            if self.on_floor and self.armed:
                self._took_off = True
            self.on_floor = False
        was_landed = self.landed
        a_n, a_e = self._to_estimate_frame(self.a[0], self.a[1])  # the IMU, rotated by EKF2
        e.predict(self._t, dt, (a_n, a_e, self.a[2]), self.p[2], was_landed)
        self.land.update(LandInputs(self.armed, self.thrust, descent_sp, e.vd,
                                    math.hypot(e.vn, e.ve), e.dist_bottom, e.range_seen),
                         self._t)
        if self.landed and not was_landed:
            self._t_landed = self._t
        if self.armed:
            self.battery_pct = max(0.0, self.battery_pct - cfg.battery_drain_pct_s * dt)
        self._truth = self._make_truth()
        self._record_tilt()
        for handler in list(self._step_handlers):
            handler(self._truth)
