"""CI-sized closed loop: the simulated PX4 flies on the agent's radar flow alone.

A few seconds of real-time flight in the arena: take off, hold, a short exploration with
avoidance, land. The full report (20 s loiters per profile, 20 seeded missions, a profile
switch) is ``batmobility evaluate flight``; this test catches a broken loop.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np

from batmobility.demo import start_demo
from batmobility.evaluate_flight import FlightEvaluation, MissionResult, write_report

MODELS = Path(os.environ["BATMOBILITY_TEST_MODELS"]) if "BATMOBILITY_TEST_MODELS" in os.environ \
    else None


def test_take_off_hold_explore_land_on_radar_flow(tmp_path: Path) -> None:
    demo = start_demo("40hz", station=False, viser=False, models_dir=MODELS, data_dir=tmp_path)
    agent = demo.agent
    mission = {"name": "ci", "limits": {"max_speed_m_s": 0.4, "max_altitude_m": 2.0},
               "steps": [{"type": "takeoff", "altitude_m": 1.0},
                         {"type": "hover", "duration_s": 6},
                         {"type": "explore", "speed_m_s": 0.3, "duration_s": 4},
                         {"type": "land"}]}
    try:
        agent.missions.upload("ci", mission)
        agent.missions.start()
        ex = agent.missions.executor
        assert ex is not None
        assert ex.wait(90) == "finished", [e.message for e in ex.events]
        track = demo.world.track()
        summary = demo.world.summary()
        c = dict(agent.counters.values)
    finally:
        demo.close()
    altitude = -track[:, 3]
    assert 0.7 < altitude.max() < 1.4
    assert altitude[-1] < 0.05  # landed
    assert summary["collisions"] == 0
    assert summary["min_clearance_m"] > 0.3
    assert track[0, 0] <= summary["closest_t_s"] <= track[-1, 0]
    flying = track[altitude > 0.8]
    drift = np.linalg.norm(flying[:, 1:3] - flying[0, 1:3], axis=1)
    assert drift.max() < 1.5  # it holds roughly where it is; the report measures precision
    assert c["down_valid"] > 0.5 * c["down_updates"]


def test_a_demo_that_ends_in_the_air_lands_before_it_closes(tmp_path: Path) -> None:
    """The demo ends mid-hover (its duration ran out, the mission failed, PX4 took over):
    it lands the vehicle while the radars and the agent still feed PX4. Before, it closed
    at once, and a real PX4 landed blind on its distance-sensor failsafe (SITL,
    2026-12-24)."""
    demo = start_demo("40hz", station=False, viser=False, models_dir=MODELS, data_dir=tmp_path)
    agent = demo.agent
    mission = {"name": "long", "limits": {"max_speed_m_s": 0.4, "max_altitude_m": 2.0},
               "steps": [{"type": "takeoff", "altitude_m": 1.0},
                         {"type": "hover", "duration_s": 120}, {"type": "land"}]}
    try:
        agent.missions.upload("long", mission)
        agent.missions.start()
        ex = agent.missions.executor
        assert ex is not None
        end = time.monotonic() + 60
        while ex.step < 1 and time.monotonic() < end:
            time.sleep(0.2)
        assert ex.step == 1, [e.message for e in ex.events]
        flows_before = sum(demo.world.query()["flow_counts"])
        outcome = demo.land_before_closing(threading.Event(), timeout_s=45)
        q = demo.world.query()
    finally:
        demo.close()
    assert outcome == "landed"
    assert ex.state == "aborted"  # ended on the ground, not left "landing"
    assert q["altitude_m"] < 0.05
    assert sum(q["flow_counts"]) > flows_before + 40  # flow kept coming during the descent


def test_report_explains_a_close_approach(tmp_path: Path) -> None:
    close = MissionResult(3, "finished", 1, 0.1, 7.0, "net (2.6, -2.0)-(2.6, -0.8) at t=40.0 s",
                          ["t-0.50 s veer_right      blocked=L-- p=(0.92, 0.01, 0.00)"])
    ev = FlightEvaluation(missions=[MissionResult(0, "finished", 0, 0.6, 8.0), close])
    text = write_report(ev, tmp_path).read_text()
    assert "success 1/2, collisions 1, minimum clearance 0.10 m" in text
    assert "Seed 3, 0.10 m from net" in text and "veer_right      blocked=L--" in text
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["missions"][1]["decisions"] == close.decisions
    assert not data["missions"][1]["success"]
