"""What PX4 SITL showed and the simulated PX4 now does too (issue: land, take off, hold).

Each test fails on the code before the fix: the simulated PX4 called "landed" the instant it
touched, its local z on the ground was 0, it armed without a distance sensor and landed with
position control when it had no position; the agent aborted landings whose radar went blind
and climbed to a height above PX4's EKF origin.
"""

from __future__ import annotations

import math

import pytest

from onboard_agent.flight import px4
from onboard_agent.flight.arming import DISTANCE, ESTIMATOR, arming_hints, readiness_hints
from onboard_agent.flight.clock import ScaledClock
from onboard_agent.flight.failsafe import FailsafeConfig
from onboard_agent.flight.link import CommandFailed, MavLink
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.flight.offboard import Offboard
from onboard_agent.flight.telemetry import Telemetry, VehicleState
from onboard_agent.sim.px4.run import SimRun
from onboard_agent.sim.px4.vehicle import SimVehicle, TrueState

SCALE = 2.0  # slower than other flight tests: a stall of the suite stays under PX4 timeouts


def _mission(*steps: dict):
    return mission_from_dict({"name": "px4", "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, *steps, {"type": "land"}]}, "test", 1.84)


def _landed_log(run: SimRun) -> list[tuple[float, bool, float]]:
    """(time, land detector says landed, true altitude) after every physics step."""
    log: list[tuple[float, bool, float]] = []
    run.vehicle.on_step(lambda tr: log.append((tr.t, run.vehicle.landed, tr.altitude_m)))
    return log


def test_landing_with_the_radar_blind_near_the_ground_finishes() -> None:
    """PX4 calls the touchdown seconds after it (radar blind below 0.2 m, dist_bottom
    invalid: 3 x 1 s after the thrust wound down); the agent keeps descending meanwhile and
    calls the mission finished, never aborted."""
    run = SimRun(_mission({"type": "hover", "duration_s": 2}), 40.0, ScaledClock(SCALE))
    log = _landed_log(run)
    r = run.run(timeout_s=120, linger_s=0.5)
    assert r.state == "finished", [e.message for e in r.events][-4:]
    assert not [e for e in r.events if e.kind == "aborted"]
    assert not [e for e in r.events if e.kind == "failsafe" and "LAND:" in e.message]
    flying = next(i for i, (_, _, alt) in enumerate(log) if alt > 0.1)
    touch = next(t for t, _, alt in log[flying:] if alt == 0.0)
    called = next(t for t, landed, _ in log[flying:] if landed)
    assert 3.0 <= called - touch <= 8.0
    assert r.track[-1].altitude_m == 0.0 and not r.track[-1].armed


def test_take_off_height_is_above_the_ground_not_the_ekf_origin() -> None:
    """PX4's local z rests at -0.10 m on the ground (its baro origin); "1.0 m" is 1.0 m of
    true height above the floor, held within 5 cm for the whole hover."""
    run = SimRun(_mission({"type": "hover", "duration_s": 10}), 40.0, ScaledClock(SCALE))
    ground_z: list[float] = []
    heights: list[TrueState] = []

    def on_event(e) -> None:
        if e.kind == "step" and e.step == 0:
            ground_z.append(run.stack.telemetry.state.z)

    def on_step(tr: TrueState) -> None:
        ex = run.executor
        if ex is not None and ex.step == 1 and ex.events[-1].kind != "step":
            heights.append(tr)

    run.vehicle.on_step(on_step)
    r = run.run(on_event, timeout_s=120)
    assert r.state == "finished", [e.message for e in r.events][-4:]
    assert ground_z and ground_z[0] == pytest.approx(-0.10, abs=0.03)
    hover = [tr.altitude_m for tr in heights if tr.t > heights[0].t + 1.0]
    assert len(hover) > 100
    assert max(abs(h - 1.0) for h in hover) < 0.05


def test_arming_is_refused_while_the_distance_sensor_is_missing(
    link: tuple[MavLink, Telemetry], vehicle: SimVehicle, clock: ScaledClock
) -> None:
    """SYS_HAS_NUM_DIST = 1 and flow without DISTANCE_SENSOR: PX4 refuses, and the hint names
    the distance sensor."""
    lk, tel = link
    vehicle.params["SYS_HAS_NUM_DIST"] = (1, vehicle.params["SYS_HAS_NUM_DIST"][1])
    ob = Offboard(lk, tel)
    stop = clock.now() + 3.0
    while clock.now() < stop:  # 40 Hz quality-0 flow, no DISTANCE_SENSOR
        lk.send(lk.encoder.optical_flow_rad_encode(0, 0, 25000, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0,
                                                   0, -1.0))
        clock.sleep(0.025)
    assert tel.state.velocity_valid
    with pytest.raises(CommandFailed, match="TEMPORARILY_REJECTED"):
        ob.arm()
    assert tel.wait_for(lambda s: any("distance sensor" in t for t in s.statustext), 2.0)
    assert arming_hints(tel.state.statustext) == [DISTANCE]
    assert not vehicle.armed


def test_hints_for_an_estimator_that_is_not_ready() -> None:
    texts = ("[3] Arming denied: horizontal velocity estimate invalid",)
    assert arming_hints(texts) == [ESTIMATOR]
    assert readiness_hints(VehicleState(link_up=True)) == [ESTIMATOR]
    assert arming_hints(("[6] Landing detected, disarmed",)) == []


def test_blind_land_keeps_the_velocity_it_had() -> None:
    """Flow lost at 0.3 m/s: after EKF2_NOAID_TOUT PX4 has no position, lands blind (level,
    no horizontal control) and the vehicle drifts on while it descends."""
    m = _mission({"type": "velocity", "vx": 0.3, "duration_s": 20})
    run = SimRun(m, 40.0, ScaledClock(SCALE),
                 failsafe=FailsafeConfig(flow_hover_after_s=5.0, flow_land_after_s=10.0))
    track: list[tuple[float, str, float, float]] = []

    def on_step(tr: TrueState) -> None:
        track.append((tr.t, run.vehicle.mode.name, tr.position[0], tr.altitude_m))

    def on_event(e) -> None:
        if e.kind == "progress" and e.step == 1 and e.message.startswith("3."):
            run.feeder.paused = True

    run.vehicle.on_step(on_step)
    run.run(on_event, timeout_s=120, linger_s=1.0)
    assert any("blind land" in t for t in run.vehicle.statustexts)
    i = next(k for k, row in enumerate(track) if row[1] == "AUTO.LAND")
    j = next(k for k in range(i, len(track)) if track[k][3] == 0.0)
    assert track[j][2] - track[i][2] > 0.3  # drifted on during the blind descent
    assert run.vehicle.mode == px4.LAND or not run.vehicle.armed
    assert math.isfinite(track[-1][2])


def test_take_off_through_px4s_ramp_with_the_radar_blind() -> None:
    """PX4 ramps its thrust for MPC_TKO_RAMP_T and says "in air" ~2.5 s before lift-off; the
    radar is blind below 0.2 m. The agent's flow rule must not hover the vehicle on the
    ground (PX4 SITL: HOVER after 2.5 s, LAND after 3 s, the mission aborted on the ground)."""
    run = SimRun(_mission({"type": "hover", "duration_s": 1}), 40.0, ScaledClock(SCALE))
    log = _landed_log(run)
    r = run.run(timeout_s=120)
    assert r.state == "finished", [e.message for e in r.events][-4:]
    assert not [e for e in r.events if e.kind == "failsafe" and e.step == 0]
    in_air = next(t for t, landed, _ in log if not landed)
    lift = next(t for t, _, alt in log if alt > 0.01)
    assert lift - in_air > 1.5  # PX4's ramp: in air long before the wheels leave
