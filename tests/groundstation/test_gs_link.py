"""The real GroundStationLink against a real uvicorn station: hello/auth, telemetry, command
round trips, reconnect, refusal of bad tokens and malformed messages, bounded queue."""

from __future__ import annotations

import httpx
import pytest
from gs_helpers import AGENT, OP_HEADERS, VIEW_HEADERS, LiveStation, agent_key, make_settings, serve
from gs_vehicle import SyntheticVehicle
from helpers import wait_for

from groundstation.app import create_app
from onboard_agent.protocol import Ack, Command, Event
from onboard_agent.runtime.gslink import GroundStationLink


def test_vehicle_telemetry_reaches_the_station(live: LiveStation, vehicle: SyntheticVehicle):
    wait_for(lambda: "state" in live.station.vehicles.sessions["sim1"].latest)
    r = httpx.get(f"{live.http}/api/vehicles/sim1", headers=VIEW_HEADERS)
    assert r.status_code == 200
    body = r.json()
    assert body["connected"] and body["agent_version"] == "synthetic-test"
    flow = body["latest"]["flow"]
    # the synthetic vehicle keeps flow = v / altitude: the station must pass values unchanged
    assert flow["flow_x"] == pytest.approx(flow["vx"] / flow["altitude"])
    assert body["latest"]["state"]["profile"] == "40hz"
    assert body["malformed"] == 0


def test_profile_switch_round_trip(live: LiveStation, vehicle: SyntheticVehicle):
    r = httpx.post(
        f"{live.http}/api/vehicles/sim1/profile", json={"profile": "50hz"}, headers=OP_HEADERS
    )
    assert r.status_code == 200, r.text
    ack = r.json()
    assert ack["ok"] is True and ack["detail"]["switch_time_ms"] > 0
    assert vehicle.profile == "50hz"
    assert vehicle.commands[-1].body.kind == "profile_switch"


def test_refusal_reason_is_surfaced(live: LiveStation, vehicle: SyntheticVehicle):
    r = httpx.post(f"{live.http}/api/vehicles/sim1/mission/start", headers=OP_HEADERS)
    assert r.status_code == 200
    assert r.json() == {
        "type": "ack",
        "id": r.json()["id"],
        "ok": False,
        "reason": "no mission uploaded",
        "detail": None,
    }


def test_viewer_cannot_command(live: LiveStation, vehicle: SyntheticVehicle):
    for headers, code in (
        ({}, 401),
        ({"Authorization": "Bearer nope-nope-nope-nope"}, 401),
        (VIEW_HEADERS, 403),
        ({"Authorization": f"Bearer {AGENT}"}, 401),
    ):
        r = httpx.post(f"{live.http}/api/vehicles/sim1/land", headers=headers)
        assert r.status_code == code
    assert vehicle.commands == []  # nothing reached the vehicle


def test_bad_agent_token_is_rejected(live: LiveStation):
    link = GroundStationLink(
        live.agent_url,
        "intruder",
        "x" * 24,
        lambda c: Ack.success(c),
        backoff_min_s=0.05,
        backoff_max_s=0.1,
    )
    link.start()
    try:
        wait_for(lambda: link.stats()["rejected"] >= 1)
        assert not link.connected
        assert "not enrolled here or wrong key" in link.last_error
        assert "intruder" not in live.station.vehicles.sessions
    finally:
        link.stop()


def test_agent_restart_recovers(live: LiveStation):
    def handler(c: Command) -> Ack:
        return Ack.success(c)

    first = GroundStationLink(live.agent_url, "v2", agent_key("v2"), handler)
    first.start()
    assert first.wait_connected(5)
    first.stop()
    wait_for(lambda: not live.station.vehicles.sessions["v2"].connected)
    second = GroundStationLink(live.agent_url, "v2", agent_key("v2"), handler)
    second.start()
    try:
        assert second.wait_connected(5)
        r = httpx.post(f"{live.http}/api/vehicles/v2/land", headers=OP_HEADERS)
        assert r.status_code == 200 and r.json()["ok"]
    finally:
        second.stop()


def test_link_reconnects_after_station_restart(tmp_path):
    app = create_app(make_settings(tmp_path))
    gen = serve(app)
    live = next(gen)
    link = GroundStationLink(
        live.agent_url,
        "v3",
        agent_key("v3"),
        lambda c: Ack.success(c),
        backoff_min_s=0.05,
        backoff_max_s=0.2,
    )
    link.start()
    try:
        assert link.wait_connected(5)
        port = live.port
        gen.close()  # station goes away
        wait_for(lambda: not link.connected)
        app2 = create_app(make_settings(tmp_path))
        gen2 = serve(app2, port)
        next(gen2)
        wait_for(lambda: link.connected, timeout=10)
        assert link.stats()["connects"] == 2
        gen2.close()
    finally:
        link.stop()


def test_send_never_blocks_and_counts_drops():
    # no station at all: the queue fills, the oldest items are dropped and counted
    link = GroundStationLink(
        "ws://127.0.0.1:9/api/agent", "v4", agent_key("v4"), lambda c: Ack.success(c), queue_size=8
    )
    link.start()
    try:
        results = [
            link.send(Event(t=1.0, level="info", source="agent", text=str(i))) for i in range(100)
        ]
        assert results[:8] == [True] * 8 and not any(results[8:])
        stats = link.stats()
        assert stats["dropped"] == 92 and stats["queued"] == 8
    finally:
        link.stop()
