"""Executor controls: pause holds position and stops the step clock, resume, abort lands."""

from __future__ import annotations

import threading

import pytest

from onboard_agent.errors import UserError
from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.executor import MissionEvent
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.flight.offboard import SetpointLimits
from onboard_agent.sim.px4.run import SimRun

SCALE = 5.0


def _mission(*steps: dict):
    return mission_from_dict({"name": "ex", "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, *steps, {"type": "land"}]}, "test", 1.84)


def _velocity_leg(pause: bool) -> tuple[float, dict[str, float], list[str]]:
    """Fly take-off, a 4 s leg at 0.4 m/s and land; return the distance the leg flew (the
    furthest true x minus the true x when the leg started, so the take-off's drift does not
    count), the pause marks and the event kinds."""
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
            marks["start"] = run.vehicle.truth().position[0]
            if pause:
                threading.Thread(target=control, daemon=True).start()

    r = run.run(on_event, timeout_s=120)
    assert r.state == "finished"
    return max(t.position[0] for t in r.track) - marks["start"], marks, [e.kind for e in r.events]


def test_pause_resume_keeps_the_planned_distance() -> None:
    # The same leg without a pause is the reference: PX4's PI velocity loop (MPC_XY_VEL_*)
    # overshoots a velocity step, so a 4 s leg at 0.4 m/s flies about 1.8 m, not 1.6 m
    reference, _, _ = _velocity_leg(pause=False)
    assert reference == pytest.approx(1.6, rel=0.2)
    flown, marks, kinds = _velocity_leg(pause=True)
    assert kinds.index("paused") < kinds.index("resumed")
    # held while paused (a leg that went on would fly 1.2 m): a pause holds velocity, as PX4
    # does, and the tilt error's push that the velocity integrator has not yet taken up
    # carries it 1.5-5 cm in the 3 s
    assert abs(marks["x1"] - marks["x0"]) < 0.1
    # the 4 s leg still flew its full distance: paused time did not count (a leg that counted
    # it would stop after 1.5 s, about 0.7 m; one that restarted would fly about 2.5 m)
    assert flown == pytest.approx(reference, abs=0.1)


def test_abort_hands_landing_to_px4() -> None:
    run = SimRun(_mission({"type": "hover", "duration_s": 30}), 40.0, ScaledClock(SCALE))
    states: list[str] = []

    def on_event(e: MissionEvent) -> None:
        if e.kind == "started" and run.executor is not None:
            run.executor.on_state = states.append
        if e.kind == "step" and e.step == 1 and run.executor is not None:
            run.executor.abort("test abort")

    r = run.run(on_event, timeout_s=120)
    assert r.state == "aborted"
    # every state change is reported, the last one the true end (the station's progress bar
    # once stayed at "running" after an abort): landing while PX4 brings it down, then aborted
    assert states == ["landing", "aborted"]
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
