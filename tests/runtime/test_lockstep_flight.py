"""Lockstep flights (:mod:`batmobility.lockstep`): the demo's stack on one simulated clock
flies the same flight twice, and flies: a take-off to 1 m, a hover and a landing on the
agent's radar flow (DCA1000 bytes rendered from the true state, the downward pipeline,
MAVLink to the simulated PX4). Without the forward radar (a hover needs no avoidance) and
on a sparse floor so that a flight (19 s simulated) takes a few seconds."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from typing import Any

import numpy as np
import pytest

from batmobility.evaluate_flight import fly_mission, hover_mission
from batmobility.lockstep import start_lockstep

FLOOR_POINTS = 150
"""The renderer's least floor density (the demo's adaptive one goes down to it under load):
a third of the downward rendering of the default 400."""


def _flight(profile: str, seed: int) -> dict[str, Any]:
    demo = start_lockstep(profile, seed=seed, front=False, floor_points=FLOOR_POINTS)
    try:
        state = fly_mission(demo, hover_mission(1.0), None, 60.0)
        track = demo.world.track()
        summary = demo.world.summary()
        counters = dict(demo.agent.counters.values)
        t_end = demo.clock.now()
        last = demo.agent.last_down
        ex = demo.agent.missions.executor
        events = [asdict(e) for e in ex.events] if ex is not None else []
    finally:
        demo.close()
    return {"state": state, "summary": summary, "counters": counters, "t_end": t_end,
            "height_m": float(-track[:, 3].min()), "final_down_m": float(track[-1, 3]),
            "track": track.tolist(), "events": events,
            "last_flow": None if last is None else (last.vx, last.vy, last.altitude)}


def test_a_lockstep_flight_is_the_same_flight_twice_and_flies() -> None:
    t0 = time.perf_counter()
    a = _flight("40hz", seed=3)
    wall_s = time.perf_counter() - t0
    b = _flight("40hz", seed=3)
    assert json.dumps(a, default=str) == json.dumps(b, default=str)  # identical, bit for bit
    assert a["state"] == "finished"
    assert 0.9 < a["height_m"] < 1.15  # took off to the 1 m of the mission
    assert abs(a["final_down_m"]) < 0.01  # and landed
    assert 10.0 < a["t_end"] < 40.0  # simulated seconds of the flight
    kinds = [e["kind"] for e in a["events"]]
    assert kinds[0] == "started" and kinds[-1] == "finished" and kinds.count("step") == 3
    c = a["counters"]  # the downward radar ran at 40 Hz of simulated time, every frame used
    assert c["down_frames"] == c["flow_sent"] and abs(c["down_frames"] / a["t_end"] - 40) < 2
    assert c["down_valid"] > 0.2 * c["down_frames"]  # the pipeline gave valid flow in the air
    assert a["summary"]["distance_m"] > 0.0  # it moved (drift of the hover included)
    assert np.isfinite(a["summary"]["min_clearance_m"])
    print(f"lockstep flight: {a['t_end']:.1f} s simulated in {wall_s:.1f} s")


@pytest.mark.slow
def test_another_seed_is_another_flight() -> None:
    """The seed reaches the flight (scene and radar noise): not one fixed answer."""
    a, b = _flight("40hz", seed=3), _flight("40hz", seed=4)
    assert a["state"] == b["state"] == "finished"
    assert a["track"] != b["track"]


def _auto_flight() -> dict[str, Any]:
    """Take off, hover, a cruise at 1.7 m/s (beyond the 30 Hz profile's v_max of 1.62 m/s),
    hover, land, with ``profile auto`` on from 30 Hz and 30 Hz preferred (so that only the
    speed rule moves it): the policy switches on the simulated clock, the radars restart on
    the new profile."""
    prefer = ["30hz", "40hz"]
    auto = {"enabled": True, "candidates": prefer, "prefer_hold": prefer,
            "prefer_cruise": prefer, "prefer_approach": prefer}
    demo = start_lockstep("30hz", seed=3, front=False, floor_points=FLOOR_POINTS,
                          max_speed_m_s=1.8, profile_auto=auto)
    mission = {"name": "auto", "limits": {"max_speed_m_s": 1.8, "max_altitude_m": 2.0},
               "steps": [{"type": "takeoff", "altitude_m": 1.0},
                         {"type": "hover", "duration_s": 2.0},
                         {"type": "velocity", "vy": 1.7, "duration_s": 1.0},
                         {"type": "hover", "duration_s": 3.0}, {"type": "land"}]}
    try:
        state = fly_mission(demo, mission, None, 60.0)
        events = [(e.source, e.text) for e in demo.agent.events if e.source == "profile"]
        counters = dict(demo.agent.counters.values)
        profile, t_end = demo.agent.profile.name, demo.clock.now()
        periods = demo.world.query()["frame_period_ms"]
    finally:
        demo.close()
    return {"state": state, "events": events, "counters": counters, "profile": profile,
            "t_end": t_end, "periods": periods}


def test_profile_auto_switches_in_lockstep_the_same_way_twice() -> None:
    a = _auto_flight()
    assert a == _auto_flight()  # the switches are part of the deterministic flight
    assert a["state"] == "finished"
    texts = [t for _, t in a["events"]]
    auto = [t for t in texts if t.startswith("auto 30hz -> 40hz")]
    assert auto and "30hz v_max 1.62 m/s does not fit" in auto[0]
    # the agent's own switch event, the radar restart taking the modelled time
    assert "switched to 40hz in 134 ms (radar restarted, FIFO flushed)" in texts
    assert a["counters"]["switches"] == len([t for t in texts if t.startswith("switched")])
    rate = float(a["profile"].removesuffix("hz"))  # the radar frames at the final profile
    assert a["periods"]["down"] == pytest.approx(1000 / rate, rel=0.05)
