"""The built-in PX4's heading error: EKF2 without GPS references its magnetometer heading to
EKF2_MAG_DECL (0 by default) instead of the site's declination, so everything it estimates
is rotated by the difference: the vehicle flies where its nose points (flow and setpoints
are in the body frame) but PX4's position estimate turns away from the true path, a drift of
sin(error) x path (PX4 SITL at its default home: EKF2's yaw 3-4 deg off SIH's truth,
docs/px4.md)."""

from __future__ import annotations

import math

import pytest

from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.executor import MissionEvent
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.sim.px4.run import SimRun
from onboard_agent.sim.px4.vehicle import SimVehicleConfig


def _turn_deg(declination_deg: float) -> float:
    """Bearing of PX4's estimated minus the true displacement over a 4 s leg at 0.4 m/s
    (deg)."""
    m = mission_from_dict({"name": "north", "steps": [
        {"type": "takeoff", "altitude_m": 1.0},
        {"type": "velocity", "vx": 0.4, "duration_s": 4},
        {"type": "land"}]}, "test", 1.84)
    run = SimRun(m, 40.0, ScaledClock(5.0))
    run.vehicle.config = SimVehicleConfig(listen_port=0, mag_declination_deg=declination_deg)
    marks: dict[int, tuple[float, float, float, float]] = {}

    def on_event(e: MissionEvent) -> None:
        if e.kind == "step" and e.step in (1, 2):
            p, est = run.vehicle.truth().position, run.vehicle.est
            marks[e.step] = (p[0], p[1], est.pn, est.pe)

    r = run.run(on_event, timeout_s=120)
    assert r.state == "finished"
    a, b = marks[1], marks[2]
    true_n, true_e, est_n, est_e = (b[k] - a[k] for k in range(4))
    assert math.hypot(true_n, true_e) > 1.0
    turn = math.atan2(est_e, est_n) - math.atan2(true_e, true_n)
    return math.degrees(math.atan2(math.sin(turn), math.cos(turn)))


def test_declination_unknown_to_ekf2_turns_the_estimate() -> None:
    assert _turn_deg(0.0) == pytest.approx(0.0, abs=1.0)
    # EKF2_MAG_DECL 0 at a site 6 deg east: EKF2's heading, and its path, 6 deg to the west
    assert _turn_deg(6.0) == pytest.approx(-6.0, abs=1.0)
