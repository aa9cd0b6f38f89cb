"""PX4's multicopter land detector and vertical thrust, for the simulated PX4.

Copied behaviour (facts of PX4's ``MulticopterLandDetector`` and ``mc_pos_control``, not its
code): three states in a row, each needing its conditions for ``T / 3`` before it turns on and
dropping at once when they fail, with ``T`` = 1 s, or 3 s while a range sensor has been seen
but the distance to the ground is not valid now (a radar blind below its minimum range):

- ground contact: low thrust (below MPC_THR_MIN + 0.6 x (hover - MPC_THR_MIN)), a commanded
  descent faster than 1.1 x LNDMC_Z_VEL_MAX, estimated |vz| below LNDMC_Z_VEL_MAX (2.5 x once
  landed), estimated horizontal speed below LNDMC_XY_VEL_MAX, and, while the distance to the
  ground is valid, that distance below 1 m;
- maybe landed: ground contact held, thrust below MPC_THR_MIN + 0.1 x (hover - MPC_THR_MIN);
- landed: maybe landed held.

Thrust (0..1, hover at MPC_THR_HOVER) comes from a PI vertical-velocity controller on the
*estimated* vertical velocity (MPC_Z_VEL_P_ACC, MPC_Z_VEL_I_ACC, acceleration units), as in
PX4: pressed on the floor with a descent commanded, the integrator winds the thrust down over
seconds before ground contact can be seen. Once ground contact is detected in flight, PX4
commands zero thrust and resets the integrator, and so does this model.
"""

from __future__ import annotations

from dataclasses import dataclass

G = 9.80665


@dataclass(frozen=True)
class LandInputs:
    """What PX4's land detector reads, one physics step. Speeds m/s (NED, z down)."""

    armed: bool
    thrust: float  # collective thrust, 0..1
    descent_sp: float  # commanded vertical velocity, down positive; nan: none
    vz: float  # estimated vertical velocity
    vxy: float  # estimated horizontal speed
    dist_bottom: float  # estimated distance to the ground, m; nan: not valid
    range_seen: bool  # a range sensor has been fused at least once


class Hysteresis:
    """On after its condition held for ``delay_s``; off at once when it fails."""

    def __init__(self) -> None:
        self.state = False
        self._since = float("nan")

    def update(self, condition: bool, t: float, delay_s: float) -> bool:
        if not condition:
            self.state, self._since = False, float("nan")
        elif not self.state:
            if self._since != self._since:  # nan: the condition starts holding now
                self._since = t
            self.state = t - self._since >= delay_s
        return self.state


class LandDetector:
    """PX4's ground contact -> maybe landed -> landed chain (module doc)."""

    def __init__(self, params: dict[str, tuple[float, int]]) -> None:
        self.params = params
        self.ground_contact = Hysteresis()
        self.maybe_landed = Hysteresis()
        self.landed_h = Hysteresis()
        self.landed_h.state = True  # PX4 boots landed
        self.maybe_landed.state = True

    def p(self, name: str) -> float:
        return self.params[name][0]

    @property
    def landed(self) -> bool:
        return self.landed_h.state

    def update(self, x: LandInputs, t: float) -> bool:
        """Advance to time ``t`` (s); returns the landed state."""
        if not x.armed:
            for h in (self.ground_contact, self.maybe_landed, self.landed_h):
                h.state = True
            return True
        thr_min, hover = self.p("MPC_THR_MIN"), self.p("MPC_THR_HOVER")
        z_max = self.p("LNDMC_Z_VEL_MAX") * (2.5 if self.landed else 1.0)
        dist_valid = x.dist_bottom == x.dist_bottom
        period = 3.0 if x.range_seen and not dist_valid else 1.0
        low_thrust = x.thrust <= thr_min + (hover - thr_min) * 0.6
        descending = x.descent_sp >= 1.1 * self.p("LNDMC_Z_VEL_MAX")
        if not (self.maybe_landed.state or self.landed):
            low_thrust = low_thrust and descending
        contact = (low_thrust and abs(x.vz) < z_max and x.vxy < self.p("LNDMC_XY_VEL_MAX")
                   and (not dist_valid or x.dist_bottom < 1.0))
        self.ground_contact.update(contact, t, period / 3)
        minimal = x.thrust <= thr_min + (hover - thr_min) * 0.1
        self.maybe_landed.update(minimal and self.ground_contact.state, t, period / 3)
        return self.landed_h.update(self.maybe_landed.state, t, period / 3)


class VerticalThrust:
    """PX4's vertical velocity PI loop -> collective thrust (module doc)."""

    def __init__(self, params: dict[str, tuple[float, int]], max_accel_m_s2: float) -> None:
        self.params = params
        self.max_accel = max_accel_m_s2
        self.integral = 0.0  # m/s^2, down positive

    def p(self, name: str) -> float:
        return self.params[name][0]

    def reset(self) -> None:
        self.integral = 0.0

    def thrust(self, vz_sp: float, vz_est: float, dt: float) -> float:
        """Thrust 0..1 for the commanded and estimated vertical velocity (m/s, down)."""
        err = vz_sp - vz_est
        self.integral = max(-self.max_accel, min(self.max_accel,
                                                 self.integral + self.p("MPC_Z_VEL_I_ACC")
                                                 * err * dt))
        a_down = self.p("MPC_Z_VEL_P_ACC") * err + self.integral
        a_down = max(-self.max_accel, min(self.max_accel, a_down))
        hover = self.p("MPC_THR_HOVER")
        return max(self.p("MPC_THR_MIN"), min(1.0, hover * (1.0 - a_down / G)))

    def accel_down(self, thrust: float) -> float:
        """True vertical acceleration (m/s^2, down) that ``thrust`` gives in free air."""
        return G * (1.0 - thrust / self.p("MPC_THR_HOVER"))
