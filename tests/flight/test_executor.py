"""Executor controls: pause holds position and stops the step clock, resume, abort lands."""

from __future__ import annotations

import threading

import pytest

from onboard_agent.errors import UserError
from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.executor import MissionEvent
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.flight.offboard import SetpointLimits
from onboard_agent.sim.vehicle_run import SimRun

SCALE = 5.0


def _mission(*steps: dict):
    return mission_from_dict({"name": "ex", "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, *steps, {"type": "land"}]}, "test", 1.84)


def test_pause_resume_keeps_the_planned_distance() -> None:
    clock = ScaledClock(SCALE)
    run = SimRun(_mission({"type": "velocity", "vx": 0.4, "duration_s": 4}), 40.0, clock)
    marks: dict[str, float] = {}

    def control() -> None:
        ex = run.executor
        assert ex is not None
        clock.sleep(1.5)
        ex.pause()
        clock.sleep(1.0)  # let it come to a stop
        marks["x0"] = run.vehicle.truth().position[0]
        clock.sleep(3.0)
        marks["x1"] = run.vehicle.truth().position[0]
        ex.resume()

    def on_event(e: MissionEvent) -> None:
        if e.kind == "step" and e.step == 1:
            threading.Thread(target=control, daemon=True).start()

    r = run.run(on_event, timeout_s=120)
    assert r.state == "finished"
    kinds = [e.kind for e in r.events]
    assert kinds.index("paused") < kinds.index("resumed")
    assert abs(marks["x1"] - marks["x0"]) < 0.05  # held position while paused
    # the 4 s leg still flew its full 1.6 m: paused time did not count
    assert max(t.position[0] for t in r.track) == pytest.approx(1.6, abs=0.15)


def test_abort_hands_landing_to_px4() -> None:
    run = SimRun(_mission({"type": "hover", "duration_s": 30}), 40.0, ScaledClock(SCALE))

    def on_event(e: MissionEvent) -> None:
        if e.kind == "step" and e.step == 1 and run.executor is not None:
            run.executor.abort("test abort")

    r = run.run(on_event, timeout_s=120)
    assert r.state == "aborted"
    assert "landing: test abort" in next(e for e in r.events if e.kind == "aborted").message
    assert any(t.startswith("Landing detected") for t in run.vehicle.statustexts)
    assert r.track[-1].altitude_m == 0.0 and not r.track[-1].armed
    # well before the 30 s hover would have ended (take-off ~5 s + landing ~2 s + disarm 2 s)
    assert r.track[-1].t < 25.0


def test_mission_beyond_the_vehicle_limits_is_refused_before_flying() -> None:
    m = mission_from_dict({"name": "fast", "limits": {"max_speed_m_s": 1.5}, "steps": [
        {"type": "takeoff", "altitude_m": 1.0},
        {"type": "velocity", "vx": 1.4, "duration_s": 1},
        {"type": "land"}]}, "test", 1.84)
    run = SimRun(m, 40.0, ScaledClock(SCALE))
    run.stack.offboard.limits = SetpointLimits(max_horizontal_m_s=1.0)
    with pytest.raises(UserError, match=r"steps\[1\] \(velocity\): 1.4 m/s > "
                                        r"max_horizontal_m_s 1"):
        run.run(timeout_s=30)
    assert not run.vehicle.armed and run.stack.offboard.sent == 0
