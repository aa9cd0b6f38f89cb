"""Against a real uvicorn on 127.0.0.1: a frozen browser loses frames without slowing the
agent or other browsers; tokens never reach the access log; recordings are written to .rrd
and survive a restart; the viser scene follows the telemetry."""

from __future__ import annotations

import json
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import rerun as rr
import viser
from gs_helpers import (
    AGENT,
    OP_HEADERS,
    VIEW_HEADERS,
    VIEWER,
    agent_key,
    frozen_stream,
    make_settings,
    relay_heatmaps,
    serve,
)
from gs_vehicle import SyntheticVehicle
from helpers import wait_for
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from groundstation.app import create_app
from groundstation.scene import WEDGE_MAX_M, WEDGE_MIN_M
from onboard_agent.heatmap_frame import Heatmap, HeatmapKind
from onboard_agent.protocol import Ack, Obstacles, Pose
from onboard_agent.runtime.gslink import GroundStationLink


def test_frozen_browser_loses_frames_others_get_all(tmp_path: Path):
    gen = serve(create_app(make_settings(tmp_path, browser_queue=16)))
    live = next(gen)
    link = GroundStationLink(
        live.agent_url, "fast", agent_key("fast"), lambda c: Ack.success(c), queue_size=4096
    )
    link.start()
    assert link.wait_connected(5)
    stuck, admitted = frozen_stream(live.port, "fast", VIEWER)
    assert admitted
    healthy = connect(
        f"ws://127.0.0.1:{live.port}/api/vehicles/fast/stream",
        subprotocols=["bearer", VIEWER],
        max_size=None,
    )
    try:
        assert json.loads(healthy.recv(timeout=5))["type"] == "link"
        wait_for(lambda: live.station.hub.subscribers("fast") == 2)
        n = 400
        frames = relay_heatmaps(link, healthy, n, gap_s=0.002, timeout_s=15, seed=1)
        assert frames == list(range(n))  # the healthy browser got every frame, in order
        assert link.stats()["dropped"] == 0  # the agent was never slowed into dropping
        # the frozen tab's queue is full and it lost frames once the socket buffers filled
        subs = live.station.hub._subs["fast"]
        assert any(s.queue.full() and s.dropped > 0 for s in subs)
        assert live.station.hub.dropped("fast") == sum(s.dropped for s in subs)
    finally:
        healthy.close()
        stuck.close()
        link.stop()
        gen.close()


def test_tokens_never_reach_the_access_log(tmp_path: Path, capfd):
    gen = serve(create_app(make_settings(tmp_path)), log_level="info")
    live = next(gen)
    try:
        httpx.get(f"{live.http}/api/vehicles", headers=VIEW_HEADERS)
        httpx.post(f"{live.http}/api/recordings/stop", headers=OP_HEADERS)
        url = f"ws://127.0.0.1:{live.port}/api/vehicles/x/stream"
        with connect(url, subprotocols=["bearer", VIEWER]) as ws:
            ws.recv(timeout=5)
        link = GroundStationLink(live.agent_url, "v", agent_key("v"), lambda c: Ack.success(c))
        link.start()
        assert link.wait_connected(5)
        link.stop()
    finally:
        gen.close()
    out, err = capfd.readouterr()
    text = out + err
    assert "GET /api/vehicles" in text and "/api/agent" in text  # requests were logged...
    for tok in (VIEWER, OP_HEADERS["Authorization"].split()[1], AGENT):
        assert tok not in text  # ...without any token


def read_rrd(path: Path) -> dict[str, list]:
    """Entity path -> list of logged values (first component column) from an .rrd file."""
    out: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        batch = chunk.to_record_batch()
        cols = [c for c in batch.schema.names if ":" in c and not c.startswith("rerun")]
        if cols:
            out.setdefault(chunk.entity_path, []).extend(batch.column(cols[-1]).to_pylist())
    return out


def test_recording_round_trip_and_restart(tmp_path: Path):
    app = create_app(make_settings(tmp_path))
    gen = serve(app)
    live = next(gen)
    vehicle = SyntheticVehicle(live.agent_url, AGENT).start()
    try:
        assert vehicle.link.wait_connected(5)
        r = httpx.post(
            f"{live.http}/api/recordings/start", headers=OP_HEADERS, json={"name": "flight-1"}
        )
        assert r.json() == {"name": "flight-1"}
        assert (
            httpx.post(f"{live.http}/api/recordings/start", headers=OP_HEADERS, json={}).status_code
            == 409
        )
        time.sleep(0.8)
        httpx.post(
            f"{live.http}/api/vehicles/sim1/profile", headers=OP_HEADERS, json={"profile": "30hz"}
        )
        time.sleep(0.3)
        assert httpx.post(f"{live.http}/api/recordings/stop", headers=OP_HEADERS).json() == {
            "name": "flight-1"
        }
        listed = httpx.get(f"{live.http}/api/recordings", headers=VIEW_HEADERS).json()
        assert [x["name"] for x in listed["recordings"]] == ["flight-1"]
        download = httpx.get(f"{live.http}/api/recordings/flight-1/file", headers=VIEW_HEADERS)
        path = tmp_path / "recordings" / "flight-1.rrd"
        assert download.content == path.read_bytes()
        assert httpx.get(
            f"{live.http}/api/recordings/..%2Ftokens/file", headers=VIEW_HEADERS
        ).status_code in (404, 422)
    finally:
        vehicle.stop()
        gen.close()
    data = read_rrd(path)
    vx = np.array([v[0] for v in data["/vehicles/sim1/flow/vx"]])
    vy = np.array([v[0] for v in data["/vehicles/sim1/flow/vy"]])
    assert len(vx) > 10
    assert np.allclose(np.hypot(vx, vy), 0.8, atol=1e-6)  # the circle's speed, unchanged
    commands = [t[0] for t in data["/vehicles/sim1/commands"]]
    assert any(t.startswith("profile_switch") and t.endswith(": ok") for t in commands)
    assert len(data["/vehicles/sim1/heatmaps/down_x"]) > 10
    assert "/world/sim1/estimate" in data
    # a new station on the same data dir still lists and serves the recording
    gen = serve(create_app(make_settings(tmp_path)))
    live = next(gen)
    try:
        listed = httpx.get(f"{live.http}/api/recordings", headers=VIEW_HEADERS).json()
        assert listed["recordings"][0]["name"] == "flight-1" and not listed["active"]
    finally:
        gen.close()


def test_viser_scene_follows_telemetry(tmp_path: Path):
    gen = serve(create_app(make_settings(tmp_path, viser=True, viser_port=0)))
    live = next(gen)
    try:
        viz = httpx.get(f"{live.http}/api/viz", headers=VIEW_HEADERS).json()
        assert viz["path"] == "/viz/" and live.station.scene.server.get_host() == "127.0.0.1"
        assert httpx.get(f"http://127.0.0.1:{viz['viser_port']}/").status_code == 200
        scene = live.station.scene
        scene.offer("v", Obstacles(t=1.0, frame=1, p_left=0.0, p_center=0.5, p_right=1.0))
        scene.offer("v", Pose(t=1.0, position=(1.0, 2.0, -1.5), q_wxyz=(1.0, 0.0, 0.0, 0.0)))
        scene.offer("v", Heatmap(HeatmapKind.DOWN_X, 1, 1.0, np.zeros((8, 8), np.uint8)))
        assert scene.drain()
        assert scene.wedge_scale("v", "left") == pytest.approx(WEDGE_MIN_M)
        assert scene.wedge_scale("v", "center") == pytest.approx((WEDGE_MIN_M + WEDGE_MAX_M) / 2)
        assert scene.wedge_scale("v", "right") == pytest.approx(WEDGE_MAX_M)
        assert np.allclose(scene._nodes["v"].body.position, (1.0, 2.0, -1.5))
        assert HeatmapKind.DOWN_X in scene._nodes["v"].images
    finally:
        gen.close()


def test_3d_view_proxy_needs_a_session(tmp_path: Path):
    """/viz/ (HTTP and WebSocket) is refused without the session cookie, which only a valid
    token can open; with it, viser's page and WebSocket come through."""
    gen = serve(create_app(make_settings(tmp_path, viser=True, viser_port=0)))
    live = next(gen)
    try:
        assert httpx.get(f"{live.http}/viz/").status_code == 401
        assert httpx.get(f"{live.http}/viz/", cookies={"bm_viz": "guess"}).status_code == 401
        assert httpx.post(f"{live.http}/api/viz/session").status_code == 401
        bad = {"Authorization": "Bearer not-a-token"}
        assert httpx.post(f"{live.http}/api/viz/session", headers=bad).status_code == 401
        with httpx.Client(base_url=live.http) as client:
            r = client.post("/api/viz/session", headers=VIEW_HEADERS)
            assert r.status_code == 204
            cookie = r.headers["set-cookie"]
            assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/viz" in cookie
            assert VIEWER not in cookie
            page = client.get("/viz/")
            assert page.status_code == 200 and "Viser" in page.text
            key = client.cookies["bm_viz"]
        ws_url = f"ws://127.0.0.1:{live.port}/viz"
        proto = [Subprotocol(f"viser-v{viser.__version__}")]
        own = live.http
        with pytest.raises(InvalidStatus), connect(ws_url, subprotocols=proto, origin=own):
            pass  # no cookie: the handshake is refused
        cookie = {"Cookie": f"bm_viz={key}"}
        for origin in (None, "http://evil.example", f"http://127.0.0.1:{live.port + 1}"):
            with (  # the cookie from another page (or no browser at all) is refused
                pytest.raises(InvalidStatus),
                connect(ws_url, subprotocols=proto, additional_headers=cookie, origin=origin),
            ):
                pass
        with connect(ws_url, subprotocols=proto, additional_headers=cookie, origin=own) as ws:
            assert ws.subprotocol == proto[0]
            assert isinstance(ws.recv(timeout=10), bytes)  # viser's first scene messages
    finally:
        gen.close()
