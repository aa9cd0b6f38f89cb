"""Whole arm -> take-off -> mission -> land sequences against the simulated PX4 over UDP."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.mission import load_mission, mission_from_dict
from onboard_agent.paths import CONFIGS
from onboard_agent.sim.px4.hil_truth import SIH_DRAG_PER_S
from onboard_agent.sim.px4.ideal import room
from onboard_agent.sim.px4.run import SimRun

SCALE = 5.0  # sim and agent share one clock, 5x real time
V_MAX = 1.84


def test_square_mission_closes_the_square() -> None:
    m = load_mission(CONFIGS / "missions" / "square.toml", V_MAX)
    r = SimRun(m, 40.0, ScaledClock(SCALE)).run(timeout_s=120)
    assert r.state == "finished", r.events[-3:]
    kinds = [e.kind for e in r.events]
    assert kinds[0] == "started" and kinds[-1] == "finished"
    assert [e.message for e in r.events if e.kind == "step"] == [s.type for s in m.steps]
    assert 0.95 <= r.max_altitude_m <= 1.1
    # four 1 m legs with three right turns from where the first leg starts (the take-off
    # drifts by the tilt error EKF2's levelling leaves, flown until the velocity integrator
    # takes it up; PX4 SITL: 9-13 cm, docs/px4.md): corners at (1,0), (1,1), (0,1), back
    t_leg = next(e.t for e in r.events if e.kind == "step" and e.message == "velocity")
    o = min(r.track, key=lambda s: abs(s.t - t_leg)).position
    pts = [(t.position[0] - o[0], t.position[1] - o[1]) for t in r.track]
    for corner in [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]:
        assert min(math.dist(p, corner) for p in pts) < 0.12, corner
    end = r.track[-1]
    assert math.hypot(end.position[0] - o[0], end.position[1] - o[1]) < 0.15
    assert end.altitude_m == 0.0 and not end.armed
    assert math.degrees(end.yaw) % 360 == pytest.approx(270, abs=5)
    assert r.flow_sent > 40 * 25 and r.setpoints_sent > 20 * 25


def _mission(*steps: dict, **limits: float):
    return mission_from_dict({"name": "t", "limits": limits, "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, *steps, {"type": "land"}]}, "test", V_MAX)


def test_biased_flow_makes_the_vehicle_drift() -> None:
    """The estimator fuses the flow it receives: +0.3 m/s forward bias -> true drift back."""
    m = _mission({"type": "hover", "duration_s": 6})
    good = SimRun(m, 40.0, ScaledClock(SCALE)).run(timeout_s=120)
    bad = SimRun(m, 40.0, ScaledClock(SCALE), flow_bias_body_m_s=(0.3, 0.0)).run(timeout_s=120)
    assert good.state == bad.state == "finished", (good.events[-3:], bad.events[-3:])
    # ideal flow; the take-off drifts by the tilt error EKF2's levelling leaves until the
    # velocity integrator takes it up (PX4 SITL: 9-13 cm), and the last 0.2 m and the
    # touchdown are blind (radar minimum range): IMU bias and noise carry the estimate until
    # PX4's land detector calls it (docs/px4.md)
    assert abs(good.track[-1].position[0]) < 0.15
    # hovering ~9 s (climb + hover + descent) on flow that claims +0.3 m/s
    assert bad.track[-1].position[0] < -1.5
    assert abs(bad.track[-1].position[1]) < 0.1


def test_explore_in_a_room_never_reaches_a_wall() -> None:
    m = _mission({"type": "forward_until_blocked", "speed_m_s": 0.5, "timeout_s": 20},
                 {"type": "explore", "speed_m_s": 0.5, "duration_s": 20})
    r = SimRun(m, 40.0, ScaledClock(SCALE), walls=room(6.0, 4.0)).run(timeout_s=120)
    assert r.state == "finished"
    assert any(e.kind == "blocked" for e in r.events)
    blocked_at = next(e for e in r.events if e.kind == "blocked")
    assert blocked_at.step == 1
    # walls more than 45 deg off the heading are outside every sector: glancing passes happen
    assert r.min_wall_distance_m > 0.25
    # it kept moving: explored more than the first leg
    travelled = sum(math.dist(a.position[:2], b.position[:2])
                    for a, b in zip(r.track, r.track[1:], strict=False))
    assert travelled > 4.0


def test_a_stop_before_a_wall_holds_instead_of_creeping_on() -> None:
    """PX4's velocity loop carries its drag-compensating integral out of a cruise (about a
    7 s unwind with SIH's drag): a zero-velocity stop crept 0.45 m on toward the wall that
    stopped it. The stop holds where it came to rest instead."""
    m = _mission({"type": "forward_until_blocked", "speed_m_s": 0.5, "timeout_s": 20},
                 {"type": "hover", "duration_s": 8})
    r = SimRun(m, 40.0, ScaledClock(SCALE), walls=room(6.0, 4.0),
               drag_per_s=SIH_DRAG_PER_S).run(timeout_s=120)
    assert r.state == "finished", r.events[-3:]
    blocked = next(e for e in r.events if e.kind == "blocked").t
    hover_end = next(e.t for e in r.events if e.kind == "step" and e.message == "land")
    north = [t.position[0] for t in r.track if blocked <= t.t <= hover_end]
    # blocked within 1 m of the wall at x = 3; braking from 0.5 m/s overshoots by ~0.3 m
    assert 3.0 - max(north) > 0.55, max(north)
    rest = next(i for i, t in enumerate(r.track) if t.t >= blocked + 3.0)  # braked by then
    assert max(north) - r.track[rest].position[0] < 0.05  # no creep after it


def test_cli_mission_run_sim_end_to_end() -> None:
    code = "from batmobility.cli import main; main()"
    r = subprocess.run(
        [sys.executable, "-c", code, "mission", "run", str(CONFIGS / "missions" / "square.toml"),
         "--sim", "--time-scale", "5"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "IDEAL (simulator ground truth, not radar)" in r.stdout
    assert "finished" in r.stdout and "result: finished" in r.stdout
    no_sim = subprocess.run([sys.executable, "-c", code, "mission", "run",
                             str(CONFIGS / "missions" / "square.toml")],
                            capture_output=True, text=True, timeout=60)
    assert no_sim.returncode == 2 and "use --sim" in no_sim.stderr
