"""Every failsafe of docs/flight.md triggered and observed against the simulated PX4."""

from __future__ import annotations

import math

from onboard_agent.flight import px4
from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.executor import MissionEvent
from onboard_agent.flight.failsafe import FailsafeConfig
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.sim.px4.ideal import room
from onboard_agent.sim.px4.run import SimRun

SCALE = 5.0
V_MAX = 1.84


def _mission(*steps: dict, **limits: float):
    return mission_from_dict({"name": "fs", "limits": limits, "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, *steps, {"type": "land"}]}, "test", V_MAX)


def _at_step(run: SimRun, step: int, action):
    """An on_event hook that runs ``action()`` once when step ``step`` starts."""
    done: list[bool] = []

    def hook(e: MissionEvent) -> None:
        if e.kind == "step" and e.step == step and not done:
            done.append(True)
            action()
    return hook


def test_ground_station_lost_hovers_then_lands_and_flow_keeps_flowing() -> None:
    clock = ScaledClock(SCALE)
    cut = [math.inf]
    fs = FailsafeConfig(gs_timeout_s=1.0, gs_land_after_s=4.0)
    m = _mission({"type": "velocity", "vx": 0.4, "duration_s": 20})
    run = SimRun(m, 40.0, clock, gs_last_seen=lambda: min(clock.now(), cut[0]), failsafe=fs)
    marks: dict[str, float] = {}

    def on_event(e: MissionEvent) -> None:
        if e.kind == "step" and e.step == 1:
            cut[0] = clock.now() + 1.0  # the GS goes silent 1 s into the velocity leg
            marks["flow_at_cut"] = run.vehicle.flow_quality_counts[1]
        if e.kind == "failsafe" and e.message.startswith("HOVER"):
            marks["hover"] = clock.now()
            marks["x_hover"] = run.vehicle.truth().position[0]
        if e.kind == "failsafe" and e.message.startswith("LAND"):
            marks["land"] = clock.now()
            marks["x_land"] = run.vehicle.truth().position[0]

    r = run.run(on_event, timeout_s=120)
    assert r.state == "aborted"
    assert marks["hover"] - cut[0] >= 0.9 and marks["land"] - cut[0] >= 3.9
    # hovering: it stopped moving forward between HOVER and LAND (0.4 m/s would give 1.2 m)
    assert marks["x_land"] - marks["x_hover"] < 0.35
    assert "ground station lost" in next(e for e in r.events if e.kind == "aborted").message
    end = r.track[-1]
    assert end.altitude_m == 0.0 and not end.armed
    # the flight path kept sending valid flow while the GS was down (~5 s at 40 Hz)
    assert run.vehicle.flow_quality_counts[1] - marks["flow_at_cut"] > 150


def test_radar_stream_lost_sends_quality_zero_hovers_then_lands() -> None:
    m = _mission({"type": "velocity", "vx": 0.4, "duration_s": 20})
    run = SimRun(m, 40.0, ScaledClock(SCALE),
                 failsafe=FailsafeConfig(flow_hover_after_s=0.5, flow_land_after_s=2.0))
    counts: dict[str, list[int]] = {}

    def lose_radar() -> None:
        counts["before"] = list(run.vehicle.flow_quality_counts)
        run.feeder.paused = True

    r = run.run(_at_step(run, 1, lose_radar), timeout_s=120)
    assert r.state == "aborted"
    fs = [e.message for e in r.events if e.kind == "failsafe"]
    assert any(msg.startswith("HOVER") and "radar stream lost" in msg for msg in fs)
    assert any(msg.startswith("LAND") and "no valid flow" in msg for msg in fs)
    q0_before, good_before = counts["before"]
    q0, good = run.vehicle.flow_quality_counts
    # nothing valid was sent after the radar went away (one may have been in flight)
    assert good - good_before <= 1
    assert q0 - q0_before > 40  # but PX4 kept getting quality-0 flow (keep-alive)
    end = r.track[-1]
    assert end.altitude_m == 0.0 and not end.armed


def test_px4_link_lost_stops_commanding_and_px4_lands_itself() -> None:
    m = _mission({"type": "velocity", "vx": 0.3, "duration_s": 20})
    run = SimRun(m, 40.0, ScaledClock(SCALE))

    def radio_loss() -> None:
        run.vehicle.mute = True  # PX4 -> agent direction dies

    r = run.run(_at_step(run, 1, radio_loss), timeout_s=120, linger_s=12.0)
    assert r.state == "failed"
    assert "stopped commanding: PX4 link lost" in r.events[-1].message
    assert not run.stack.offboard.streaming
    # PX4 (simulated) saw the setpoints stop and ran its own offboard-loss failsafe
    assert any("Failsafe: offboard lost (setpoints stopped)" in t
               for t in run.vehicle.statustexts)
    assert any("Landing detected, disarmed" in t for t in run.vehicle.statustexts)
    assert r.track[-1].altitude_m == 0.0 and not r.track[-1].armed
    assert run.vehicle.mode != px4.OFFBOARD


def test_obstacle_stops_the_vehicle_whatever_the_mission_says() -> None:
    # 12 s at 0.5 m/s straight at a wall 3 m ahead: the mission asks for 6 m
    m = _mission({"type": "velocity", "vx": 0.5, "duration_s": 12})
    r = SimRun(m, 40.0, ScaledClock(SCALE), walls=room(6.0, 6.0)).run(timeout_s=120)
    assert r.state == "finished"
    north = max(t.position[0] for t in r.track)
    # detected at 1 m (obstacle range), 3-of-5 votes at 40 Hz (~0.04 m at 0.5 m/s), then
    # PX4's velocity loop (MPC_XY_VEL_P_ACC 1.8/s) stops within v/k = 0.28 m plus the tilt
    # lag (1 / MC_ROLL_P = 0.25 s, 0.12 m): it halts ~0.55 m before the wall
    assert 1.9 < north < 2.55
    assert r.min_wall_distance_m > 0.45


def test_px4_drops_offboard_when_flow_fusion_stops() -> None:
    """No valid flow for EKF2_NOAID_TOUT (5 s): PX4's velocity goes invalid, it lands."""
    m = _mission({"type": "velocity", "vx": 0.3, "duration_s": 20})
    # the agent's own flow failsafe only hovers here (land after 10 s), so PX4's acts first
    run = SimRun(m, 40.0, ScaledClock(SCALE),
                 failsafe=FailsafeConfig(flow_hover_after_s=0.5, flow_land_after_s=10.0))

    def lose_radar() -> None:
        run.feeder.paused = True

    r = run.run(_at_step(run, 1, lose_radar), timeout_s=120, linger_s=1.0)
    assert any("Failsafe: no local position, blind land" in t
               for t in run.vehicle.statustexts)
    assert r.state == "failed"
    assert "PX4 left OFFBOARD (now AUTO.LAND" in r.events[-1].message
    assert r.track[-1].altitude_m == 0.0 and not r.track[-1].armed
