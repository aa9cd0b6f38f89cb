"""The simulated PX4's airframe against PX4 SIH's (src/modules/simulation/simulator_sih).

SIH's multicopter works against a linear drag, -SIH_KDV x velocity (SIH_KDV 1.0 N/(m/s),
SIH_MASS 1.0 kg): to cruise it leans its thrust by atan(drag x v / g), and that lean is
what the radar in the loop sees as attitude. The simulated PX4 had no drag: it cruised
level. Deterministic: the physics step is called directly (no thread, no clock).
"""

from __future__ import annotations

import math

import pytest

from onboard_agent.flight import px4
from onboard_agent.sim.px4.hil_truth import SIH_DRAG_PER_S
from onboard_agent.sim.px4.land import G
from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig

DT = 0.005


def _cruise(v_north: float, seconds: float, drag: float) -> SimVehicle:
    """A vehicle in the air at 1 m, OFFBOARD with a north velocity setpoint, flown for
    ``seconds`` on an ideal IMU (no noise, no bias, so the estimate is the truth)."""
    cfg = SimVehicleConfig(listen_port=0, accel_bias_xy=(0.0, 0.0), accel_noise_m_s2=0.0,
                           gyro_noise_rad_s=0.0, baro_walk_m_per_sqrt_s=0.0, drag_per_s=drag)
    v = SimVehicle(cfg)
    v.armed, v.mode, v._took_off, v._ramp = True, px4.OFFBOARD, True, 1.0
    v.p, v.on_floor = [0.0, 0.0, -1.0], False
    v.est.pd = -1.0 + cfg.baro_offset_m
    v._sp = (v_north, 0.0, 0.0, 0.0)
    for _ in range(int(seconds / DT)):
        v._t += DT
        v._step(DT)
    return v


def test_cruise_leans_against_sihs_drag() -> None:
    s = _cruise(0.4, 20.0, SIH_DRAG_PER_S).truth()
    assert s.velocity[0] == pytest.approx(0.4, abs=0.01)  # PX4's velocity PID (I term) holds it
    assert s.pitch == pytest.approx(-math.atan(SIH_DRAG_PER_S * 0.4 / G), abs=math.radians(0.2))

