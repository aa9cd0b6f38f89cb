"""REST and WebSocket API through TestClient: auth on every route and socket, profiles,
missions, limits, CORS, token generation, malformed agent traffic."""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from gs_helpers import AGENT, OP_HEADERS, OPERATOR, VIEW_HEADERS, VIEWER, make_settings
from starlette.websockets import WebSocketDisconnect

from groundstation.app import create_app
from onboard_agent.flight.mission import load_mission
from onboard_agent.paths import CONFIGS
from onboard_agent.protocol import Flow, Hello, encode
from onboard_agent.radar.profile import load_profile
from onboard_agent.tomlio import read_toml

SQUARE = read_toml(CONFIGS / "missions" / "square.toml")


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(tmp_path))) as c:
        yield c


def hello(vid: str = "sim1", token: str = AGENT) -> str:
    return encode(Hello(version=1, vehicle_id=vid, token=token, profile="40hz"))


def api_routes(client: TestClient) -> list[tuple[str, str]]:
    """(method, path) of every documented operation."""
    paths = client.get("/openapi.json").json()["paths"]
    return [(m.upper(), p) for p, ops in paths.items() for m in ops]


def concrete(path: str) -> str:
    return path.replace("{vehicle_id}", "sim1").replace("{name}", "40hz")


def test_every_route_needs_a_token(client: TestClient):
    routes = api_routes(client)
    assert len(routes) >= 20
    bad = (
        {},
        {"Authorization": "Bearer wrong-token-wrong-token"},
        {"Authorization": OPERATOR},
        {"Authorization": f"Bearer {AGENT}"},  # a vehicle's key is no token for people
    )
    for method, path in routes:
        if (method, path) in PUBLIC:
            continue
        for headers in bad:
            r = client.request(method, concrete(path), headers=headers, json={})
            assert r.status_code == 401, (method, path, headers, r.text)


PUBLIC = {("GET", "/api/auth/check"), ("GET", "/api/recordings/shared/{key}/{file}")}
"""Routes without a token: whether a token is valid (200), and a recording's share link (the
link's key is the permission)."""


def test_token_check_tells_the_role_or_null_and_nothing_else(client: TestClient):
    for headers, role in (({}, None), ({"Authorization": "Bearer wrong-token-wrong"}, None),
                          ({"Authorization": f"Bearer {AGENT}"}, None),
                          (VIEW_HEADERS, "viewer"), (OP_HEADERS, "operator")):
        r = client.get("/api/auth/check", headers=headers)
        assert r.status_code == 200 and r.json() == {"role": role}, (headers, r.text)


def test_viewer_may_read_but_not_command(client: TestClient):
    readable = ("/api/validate/profile", "/api/validate/mission", "/api/viz/session",
                "/api/recordings/{name}/share")
    for method, path in api_routes(client):
        r = client.request(method, concrete(path), headers=VIEW_HEADERS, json={})
        if method == "GET" or path in readable:
            assert r.status_code != 403, (method, path)
        else:
            assert r.status_code == 403, (method, path, r.text)


def test_websockets_need_tokens(client: TestClient):
    for protocols in ([], ["bearer", "wrong-token-wrong"], ["bearer", AGENT], ["x", VIEWER]):
        url = "/api/vehicles/sim1/stream"
        with (
            pytest.raises(WebSocketDisconnect) as exc,
            client.websocket_connect(url, subprotocols=protocols),
        ):
            pass
        assert exc.value.code == 1008
    with client.websocket_connect(
        "/api/vehicles/sim1/stream", subprotocols=["bearer", VIEWER]
    ) as ws:
        assert ws.accepted_subprotocol == "bearer"
        first = json.loads(ws.receive_text())
        assert first["type"] == "link" and first["connected"] is False


@pytest.mark.parametrize(
    "first, reason",
    [
        (hello(token="x" * 20), "not enrolled here or wrong key"),
        (hello(token=OPERATOR), "not enrolled here or wrong key"),  # no person's token
        (hello(vid="v1"), "not enrolled here or wrong key"),  # sim1's key is not v1's
        (hello(vid="ghost"), "not enrolled here or wrong key"),
        (hello().replace('"version":1', '"version":2'), "protocol version 2 not supported"),
        ('{"type": "flow"}', "flow.t"),
        ("not json", "Invalid JSON"),
    ],
)
def test_agent_hello_is_checked(client: TestClient, first: str, reason: str):
    with client.websocket_connect("/api/agent") as ws:
        ws.send_text(first)
        reply = json.loads(ws.receive_text())
        assert reply["type"] == "reject" and reason in reply["reason"]
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_text()
        assert exc.value.code == 1008
    assert "sim1" not in client.app.state.station.vehicles.sessions


def test_malformed_agent_messages_are_counted_and_dropped(client: TestClient):
    flow = Flow(t=1.0, frame=3, vx=0.2, vy=0.0, flow_x=0.2, flow_y=0.0, altitude=1.0, quality=9)
    with client.websocket_connect(
        "/api/vehicles/sim1/stream", subprotocols=["bearer", VIEWER]
    ) as browser:
        assert json.loads(browser.receive_text())["connected"] is False
        with client.websocket_connect("/api/agent") as agent:
            agent.send_text(hello())
            assert json.loads(agent.receive_text())["type"] == "welcome"
            assert json.loads(browser.receive_text())["connected"] is True
            agent.send_text('{"type": "flow", "t": 1}')
            agent.send_bytes(b"BH\x01\x00garbage")
            agent.send_text(hello())  # a second hello is a protocol violation
            agent.send_text(encode(flow))
            # only the valid flow reaches the browser, unchanged
            assert json.loads(browser.receive_text()) == flow.model_dump()
            session = client.app.state.station.vehicles.sessions["sim1"]
            assert session.malformed == 3 and session.received == 1


def test_profiles_list_show_validate(client: TestClient):
    names = [p["name"] for p in client.get("/api/profiles", headers=VIEW_HEADERS).json()]
    assert names == ["15hz", "30hz", "40hz", "50hz"]
    shown = client.get("/api/profiles/50hz", headers=VIEW_HEADERS).json()
    ref = load_profile("50hz")
    assert shown["valid"] and shown["derived"]["down"]["v_max_m_s"] == pytest.approx(
        ref.down.v_max_m_s
    )
    assert shown["derived"]["profile"]["fifo_loops"] == ref.fifo_loops
    assert shown["cfg"]["down"].startswith("%") or "profileCfg" in shown["cfg"]["down"]
    assert client.get("/api/profiles/nope", headers=VIEW_HEADERS).status_code == 404

    bad = shown["profile"] | {"flow": shown["profile"]["flow"] | {"heatmap_rows": 999}}
    v = client.post("/api/validate/profile", headers=VIEW_HEADERS, json=bad).json()
    assert not v["valid"] and any("flow.heatmap_rows" in p and "999" in p for p in v["problems"])
    fast = shown["profile"] | {"down": shown["profile"]["down"] | {"slope_mhz_us": 400.0}}
    v = client.post("/api/validate/profile", headers=VIEW_HEADERS, json=fast).json()
    assert not v["valid"] and any("freqSlopeConst" in p for p in v["problems"])
    ok = client.post("/api/validate/profile", headers=VIEW_HEADERS, json=shown["profile"]).json()
    assert ok["valid"] and ok["problems"] == []


def test_custom_profile_create_edit_delete(client: TestClient):
    data = client.get("/api/profiles/40hz", headers=VIEW_HEADERS).json()["profile"]
    r = client.put("/api/profiles/40hz", headers=OP_HEADERS, json=data)
    assert r.status_code == 409  # shipped profiles are read-only
    mine = data | {"name": "40hz-wide", "flow": data["flow"] | {"theta_max_deg": 54.0}}
    r = client.put("/api/profiles/40hz-wide", headers=OP_HEADERS, json=mine)
    assert r.status_code == 200, r.text
    assert r.json()["derived"]["profile"]["num_angles"] == 2 * 54 / 6 + 1
    listed = client.get("/api/profiles", headers=VIEW_HEADERS).json()
    assert {"name": "40hz-wide", "source": "custom"}.items() <= listed[-1].items()
    broken = mine | {"flow": mine["flow"] | {"theta_max_deg": 55.0}}
    r = client.put("/api/profiles/40hz-wide", headers=OP_HEADERS, json=broken)
    assert r.status_code == 422 and "theta_max_deg 55" in json.dumps(r.json())
    assert client.delete("/api/profiles/40hz-wide", headers=OP_HEADERS).status_code == 204
    assert client.get("/api/profiles/40hz-wide", headers=VIEW_HEADERS).status_code == 404


def test_mission_validation_uses_the_flight_schema(client: TestClient):
    r = client.post(
        "/api/validate/mission", headers=VIEW_HEADERS, json={"mission": SQUARE, "profile": "40hz"}
    )
    check = r.json()
    ref = load_mission(CONFIGS / "missions" / "square.toml", load_profile("40hz").down.v_max_m_s)
    assert check["valid"] and check["steps"] == len(ref.steps)
    assert check["speed_limit_m_s"] == pytest.approx(
        ref.speed_limit(load_profile("40hz").down.v_max_m_s)
    )
    fast = json.loads(json.dumps(SQUARE))
    fast["steps"][2]["vx"] = 5.0
    check = client.post(
        "/api/validate/mission", headers=VIEW_HEADERS, json={"mission": fast}
    ).json()
    assert not check["valid"] and any("steps[2]" in p and "exceeds" in p for p in check["problems"])
    r = client.post(
        "/api/validate/mission", headers=VIEW_HEADERS, json={"mission": SQUARE, "profile": "nope"}
    )
    assert r.status_code == 404


def test_commands_to_absent_vehicles_fail_cleanly(client: TestClient):
    r = client.post("/api/vehicles/ghost/land", headers=OP_HEADERS)
    assert r.status_code == 404 and "unknown vehicle" in r.json()["detail"]
    r = client.post("/api/vehicles/ghost/profile", headers=OP_HEADERS, json={"profile": "30hz"})
    assert r.status_code == 404
    r = client.post("/api/vehicles/ghost/profile", headers=OP_HEADERS, json={"profile": 30})
    assert r.status_code == 422  # strict request models: no silent coercion


def test_request_size_limit(tmp_path: Path):
    with TestClient(create_app(make_settings(tmp_path, max_request_bytes=4096))) as c:
        r = c.post(
            "/api/validate/profile",
            headers=VIEW_HEADERS,
            content=b"{" + b" " * 5000 + b"}",
        )
        assert r.status_code == 413 and "4096" in r.json()["detail"]


def test_cors_is_closed_unless_configured(tmp_path: Path):
    pre = {
        "Origin": "http://evil.example",
        "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "authorization",
    }
    with TestClient(create_app(make_settings(tmp_path))) as c:
        r = c.options("/api/vehicles/sim1/land", headers=pre)
        assert "access-control-allow-origin" not in r.headers
    with TestClient(create_app(make_settings(tmp_path, cors_origins=["http://ops.example"]))) as c:
        r = c.options("/api/vehicles/sim1/land", headers=pre)
        assert "access-control-allow-origin" not in r.headers
        r = c.options("/api/vehicles/sim1/land", headers=pre | {"Origin": "http://ops.example"})
        assert r.headers["access-control-allow-origin"] == "http://ops.example"


def test_tokens_generated_once_and_private(tmp_path: Path, capsys):
    settings = make_settings(tmp_path, operator_token=None, viewer_token=None)
    create_app(settings)
    printed = capsys.readouterr().err
    path = tmp_path / "tokens.toml"
    stored = read_toml(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert len({stored["operator"], stored["viewer"]}) == 2
    for name in ("operator", "viewer"):
        assert stored[name] in printed
    create_app(settings)  # second start: same tokens, nothing printed
    assert capsys.readouterr().err == ""
    assert read_toml(path) == stored


def test_dashboard_is_served(client: TestClient):
    page = client.get("/")
    assert page.status_code == 200 and "BatMobility" in page.text
    assert client.get("/js/main.js").headers["content-type"].startswith("text/javascript")
    uplot = client.get("/vendor/uplot/uPlot.esm.js")
    assert uplot.status_code == 200 and "(v1.6.32)" in uplot.text


def test_a_share_link_opens_one_recording_without_a_token_until_it_expires(
        client: TestClient) -> None:
    station = client.app.state.station  # type: ignore[attr-defined]
    name = station.recorder.start("shared-one")
    station.recorder.stop()
    assert client.post(f"/api/recordings/{name}/share").status_code == 401
    assert client.post("/api/recordings/nope/share", headers=VIEW_HEADERS).status_code == 404
    link = client.post(f"/api/recordings/{name}/share", headers=VIEW_HEADERS).json()
    assert link["expires_s"] == 600 and link["url"].endswith(f"/{name}.rrd")
    body = client.get(link["url"])  # no Authorization header: the rerun viewer's request
    assert body.status_code == 200
    assert body.content == station.recorder.path(name).read_bytes()
    key = link["url"].split("/")[-2]
    other = station.recorder.start("shared-two")
    station.recorder.stop()
    assert client.get(f"/api/recordings/shared/{key}/{other}.rrd").status_code == 404
    assert client.get(f"/api/recordings/shared/{'x' * 32}/{name}.rrd").status_code == 404
    station.shares.ttl_s = 0.0  # a link made now is expired at once
    late = client.post(f"/api/recordings/{name}/share", headers=VIEW_HEADERS).json()["url"]
    assert client.get(late).status_code == 404
