"""The agent against the simulated world over real sockets.

Everything here is the production stack: the simulated PX4 speaks MAVLink over UDP, the
closed-loop radar simulator streams through the DCA1000 emulators (UDP) and TI CLI emulators
(ptys), the agent runs the shipped ONNX models, and the ground station is a real uvicorn
server reached over HTTP and WebSocket on 127.0.0.1.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from helpers import free_port, wait_for

from batmobility.demo import Demo, StationThread, start_demo

MODELS = Path(os.environ["BATMOBILITY_TEST_MODELS"]) if "BATMOBILITY_TEST_MODELS" in os.environ \
    else None






@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Demo]:
    d = start_demo("40hz", port=free_port(), viser=False, models_dir=MODELS,
                   data_dir=tmp_path_factory.mktemp("demo"))
    wait_for(lambda: d.agent.gs is not None and d.agent.gs.connected, 15, "station link")
    yield d
    d.close()


def api(demo: Demo, token: str | None = "operator") -> httpx.Client:
    headers = {"Authorization": f"Bearer {demo.tokens[token]}"} if token else {}
    return httpx.Client(base_url=demo.url.split("/#")[0], headers=headers, timeout=20)


def flow_messages(demo: Demo) -> int:
    """OPTICAL_FLOW_RAD messages the simulated PX4 has received so far."""
    return sum(demo.world.query()["flow_counts"])


def test_flow_reaches_px4_and_station_sees_the_vehicle(demo: Demo) -> None:
    before = flow_messages(demo)
    wait_for(lambda: flow_messages(demo) > before + 20, 10,
             "OPTICAL_FLOW_RAD at the simulated PX4")
    c = demo.agent.counters.values
    assert c["down_frames"] > 0 and c["front_frames"] > 0
    with api(demo, "viewer") as client:
        r = client.get("/api/vehicles")
        assert r.status_code == 200, r.text
        assert "bat1" in r.text


def test_commands_need_the_operator_token(demo: Demo) -> None:
    before = demo.agent.counters.values["commands"]
    with api(demo, None) as client:
        assert client.post("/api/vehicles/bat1/land").status_code == 401
    with api(demo, "viewer") as client:
        assert client.post("/api/vehicles/bat1/land").status_code == 403
        r = client.post("/api/vehicles/bat1/profile", json={"profile": "50hz"})
        assert r.status_code == 403
    assert demo.agent.counters.values["commands"] == before
    assert demo.agent.profile.name == "40hz"


def test_invalid_profile_edit_is_refused_and_nothing_changes(demo: Demo) -> None:
    from onboard_agent.radar.profile import load_profile

    data = load_profile("40hz").to_toml_dict()
    data["name"] = "too-steep"
    data["down"]["slope_mhz_us"] = 120.0  # 120 MHz/us x 40 us = 4.8 GHz sweep
    with api(demo) as client:
        r = client.post("/api/vehicles/bat1/profile/edit", json=data)
    assert r.status_code == 422
    assert "exceeds" in r.text
    assert demo.agent.profile.name == "40hz"


def test_live_profile_switch_through_the_station(demo: Demo) -> None:
    agent = demo.agent
    with api(demo) as client:
        r = client.post("/api/vehicles/bat1/profile", json={"profile": "50hz"})
    assert r.status_code == 200, r.text
    ack = r.json()
    assert ack["ok"], ack
    assert ack["detail"]["switch_time_ms"] > 0
    assert agent.profile.name == "50hz"
    switched = len(agent.switch_times_ms)
    wait_for(lambda: agent.last_down is not None and agent.last_down.heatmap is not None
             and agent.last_down.heatmap.shape == (2, 12, 24), 10,
             "a valid 50hz update (12 x 24 heatmaps)")
    # the radar really runs the new chirp: its CLI emulator was sent the 50hz cfg
    assert demo.world.query()["frame_period_ms"]["down"] == pytest.approx(20.0)
    wait_for(lambda: len(agent.switch_times_ms) > switched, 5, "switch time measured")
    # FIFO refill of 87 loops = 3 frames of 20 ms, plus the radar restart
    assert 40 < agent.switch_times_ms[-1] < 3000
    with api(demo) as client:
        r = client.post("/api/vehicles/bat1/profile", json={"profile": "40hz"})
    assert r.json()["ok"]


def test_station_outage_does_not_touch_flow_output(demo: Demo) -> None:
    station = demo.station
    assert isinstance(station, StationThread)
    port = int(demo.url.split(":")[2].split("/")[0])
    before = flow_messages(demo)
    time.sleep(2.0)
    rate_up = (flow_messages(demo) - before) / 2.0
    station.stop()
    wait_for(lambda: demo.agent.gs is not None and not demo.agent.gs.connected, 10,
             "the agent noticing the station is gone")
    before = flow_messages(demo)
    time.sleep(2.0)
    rate_down = (flow_messages(demo) - before) / 2.0
    assert rate_down >= 0.8 * rate_up > 0
    demo.station = StationThread(port, Path(demo.agent.config.recording.dir).parent,
                                 demo.tokens, viser=False)
    wait_for(lambda: demo.agent.gs is not None and demo.agent.gs.connected, 15,
             "the agent reconnecting")


def test_malformed_mission_is_refused_with_its_field(demo: Demo) -> None:
    bad = {"name": "bad", "steps": [{"type": "takeoff", "altitude_m": 1.0},
                                    {"type": "velocity", "vx": 9.0, "duration_s": 2},
                                    {"type": "land"}]}
    with api(demo) as client:
        r = client.post("/api/vehicles/bat1/mission", json={"mission_id": "bad", "mission": bad})
    assert r.status_code == 422
    assert "vx" in r.text or "speed" in r.text
    assert demo.agent.missions.mission is None or demo.agent.missions.mission_id != "bad"


def test_downward_thread_and_its_receiver_run_above_everything_else(demo: Demo) -> None:
    from onboard_agent.runtime.agent import DOWN_NICE

    agent = demo.agent
    down = agent._threads["down"].native_id
    src = agent._down_src
    assert down is not None and src is not None
    ids = [down, *src.io_thread_ids()]
    assert len(ids) == 2  # the dca1000:// source has its own receive thread
    nices = [os.getpriority(os.PRIO_PROCESS, tid) for tid in ids]
    if os.geteuid() == 0:  # allowed to raise priority: both raised
        assert nices == [DOWN_NICE, DOWN_NICE]
    elif nices != [DOWN_NICE, DOWN_NICE]:  # not allowed: left as they were, and said so
        assert any("cannot set nice" in e.text for e in agent.events)
