"""Hostile input against a real station (issue 23): names that try to be paths, vehicle
takeover with another vehicle's key, NaN / Infinity everywhere, loose mission documents,
world-readable secrets, broken files. Each case failed on the code before the fix."""

from __future__ import annotations

import json
import math
import os
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from gs_helpers import (
    AGENT,
    OP_HEADERS,
    OPERATOR,
    VIEW_HEADERS,
    VIEWER,
    LiveStation,
    agent_key,
    frozen_stream,
    make_settings,
    relay_heatmaps,
    serve,
)
from gs_vehicle import SyntheticVehicle
from helpers import wait_for
from websockets.sync.client import connect

from groundstation.app import create_app
from groundstation.enrolment import VehicleKeys
from groundstation.files import write_atomic
from onboard_agent.flight.mission import Mission
from onboard_agent.paths import CONFIGS
from onboard_agent.protocol import Ack
from onboard_agent.radar.profile import load_profile
from onboard_agent.runtime.gslink import GroundStationLink
from onboard_agent.tomlio import read_toml

SQUARE = read_toml(CONFIGS / "missions" / "square.toml")
TOKENS_TEXT = 'operator = "op-secret-0123456789"\nviewer = "view-secret-0123456789"\n'


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(tmp_path))) as c:
        yield c


def profile_data(**down: Any) -> dict[str, Any]:
    data = load_profile("40hz").to_toml_dict()
    data["down"] = data["down"] | down
    return data




# ---- names are names ------------------------------------------------------------------------
@pytest.mark.parametrize("board", ["<secret>", "../../../etc/passwd", "nosuch", "", "IWR6843"])
def test_a_board_name_is_never_a_path(client: TestClient, tmp_path: Path, board: str):
    secret = tmp_path / "secret.toml"
    secret.write_text(TOKENS_TEXT)
    name = str(secret.with_suffix("")) if board == "<secret>" else board
    body = profile_data(board=name) | {"name": "x1"}
    for method, url, headers in (
        ("POST", "/api/validate/profile", VIEW_HEADERS),
        ("PUT", "/api/profiles/x1", OP_HEADERS),
    ):
        r = client.request(method, url, headers=headers, json=body)
        assert r.status_code in (200, 422), (method, r.status_code, r.text)
        assert "secret-0123456789" not in r.text  # nothing of the file comes back
        assert "unknown board" in r.text
        if r.status_code == 200:
            assert r.json()["valid"] is False
    assert not (tmp_path / "profiles" / "x1.toml").exists()


def test_profile_and_recording_names_are_checked(client: TestClient):
    for name in ("..", ".hidden", "UPPER", "a" * 65, "x/y"):
        r = client.put(f"/api/profiles/{name}", headers=OP_HEADERS, json={"name": name})
        assert r.status_code in (404, 405, 422), (name, r.status_code)
        r = client.post("/api/recordings/start", headers=OP_HEADERS, json={"name": name})
        assert r.status_code == 422, (name, r.text)


# ---- per-vehicle credentials ----------------------------------------------------------------
def test_another_vehicles_key_cannot_take_over(live: LiveStation, vehicle: SyntheticVehicle):
    """The shared-token attack: a second agent says hello as sim1 with a valid key of another
    vehicle (v1). It is refused, the real sim1 stays connected and gets the LAND."""
    impostor_got: list[str] = []

    def impostor(cmd: Any) -> Ack:
        impostor_got.append(cmd.body.kind)
        return Ack.success(cmd)

    fake = GroundStationLink(
        live.agent_url, "sim1", agent_key("v1"), impostor, backoff_min_s=0.05, backoff_max_s=0.1
    )
    fake.start()
    try:
        wait_for(lambda: fake.stats()["rejected"] >= 2)
        assert "not enrolled here or wrong key" in fake.last_error
        assert vehicle.link.connected and vehicle.link.stats()["connects"] == 1
        r = httpx.post(f"{live.http}/api/vehicles/sim1/land", headers=OP_HEADERS, timeout=10)
        assert r.status_code == 200 and r.json()["ok"] is True
        assert [c.body.kind for c in vehicle.commands] == ["land"]
        assert impostor_got == []
    finally:
        fake.stop()


def test_a_revoked_key_closes_the_link_and_is_refused(live: LiveStation):
    link = GroundStationLink(
        live.agent_url, "v2", agent_key("v2"), Ack.success, backoff_min_s=0.05, backoff_max_s=0.2
    )
    link.start()
    try:
        assert link.wait_connected(5), link.last_error
        assert VehicleKeys.in_dir(live.station.settings.data_dir).revoke("v2")
        wait_for(lambda: not live.station.vehicles.sessions["v2"].connected)
        wait_for(lambda: link.stats()["rejected"] >= 1)
        assert not link.connected
    finally:
        link.stop()


def test_keys_file_is_private_and_holds_no_key(tmp_path: Path):
    keys = VehicleKeys.in_dir(tmp_path)
    key = keys.enrol("drone7")
    assert len(key) >= 32 and keys.check("drone7", key)
    assert not keys.check("drone7", key[:-1] + "x") and not keys.check("drone8", key)
    assert stat.S_IMODE(keys.path.stat().st_mode) == 0o600
    assert key not in keys.path.read_text()
    again = keys.enrol("drone7")  # re-keying replaces the old key
    assert not keys.check("drone7", key) and keys.check("drone7", again)
    assert keys.revoke("drone7") and not keys.check("drone7", again)
    assert not keys.revoke("drone7")


# ---- no NaN anywhere ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "patch, field",
    [
        ({"down": {"tx_start_us": math.nan}}, "down.tx_start_us"),
        ({"down": {"range_bias_m": math.inf}}, "down.range_bias_m"),
        ({"obstacle": {"obstacle_range_m": math.inf}}, "obstacle.obstacle_range_m"),
        ({"flow": {"log_power_range": [-math.inf, math.inf]}}, "flow.log_power_range"),
        ({"down": {"rx_phase_comp": [math.nan] + [0.0] * 23}}, "down.rx_phase_comp"),
        ({"update_rate_hz": math.nan}, "update_rate_hz"),
    ],
)
def test_nan_and_infinity_are_not_a_profile(
    client: TestClient, patch: dict[str, Any], field: str
):
    data = load_profile("40hz").to_toml_dict()
    for key, value in patch.items():
        data[key] = data[key] | value if isinstance(value, dict) else value
    body = json.dumps(data)  # Python writes NaN / Infinity literals, as an attacker may
    assert "NaN" in body or "Infinity" in body
    head = {"Content-Type": "application/json"}
    v = client.post("/api/validate/profile", headers=VIEW_HEADERS | head, content=body)
    assert v.status_code == 200 and v.json()["valid"] is False
    assert any(p.startswith(field) and "finite" in p for p in v.json()["problems"]), v.json()
    r = client.put("/api/profiles/40hz", headers=OP_HEADERS | head, content=body)
    assert r.status_code in (409, 422)
    data["name"] = "nanny"
    r = client.put("/api/profiles/nanny", headers=OP_HEADERS | head, content=json.dumps(data))
    assert r.status_code == 422 and not (client.app.state.station.profiles.custom())


def test_every_input_model_refuses_nan():
    """Every pydantic model that takes input (``extra="forbid"``) refuses NaN and inf."""
    import importlib
    import pkgutil

    from pydantic import BaseModel

    import batmobility
    import groundstation
    import onboard_agent

    for pkg in (onboard_agent, groundstation, batmobility):
        for mod in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if ".learn" in mod.name or mod.name.endswith("__main__"):
                continue  # torch; the CLI entry point
            importlib.import_module(mod.name)
    seen = []

    def walk(cls: type[BaseModel]) -> None:
        for sub in cls.__subclasses__():
            if sub.__module__.split(".")[0] in ("onboard_agent", "groundstation", "batmobility"):
                seen.append(sub)
            walk(sub)

    walk(BaseModel)
    inputs = [m for m in seen if m.model_config.get("extra") == "forbid"]
    assert len(inputs) > 30
    lax = [m.__qualname__ for m in inputs if m.model_config.get("allow_inf_nan", True)]
    assert lax == []


# ---- missions are strict and forwarded as validated -----------------------------------------
@pytest.mark.parametrize(
    "step, value", [("vx", "0.2"), ("duration_s", True), ("vx", math.nan), ("vy", math.inf)]
)
def test_missions_are_strict(client: TestClient, step: str, value: Any):
    doc = json.loads(json.dumps(SQUARE))
    doc["steps"][2][step] = value
    head = {"Content-Type": "application/json"}
    r = client.post(
        "/api/validate/mission", headers=VIEW_HEADERS | head, content=json.dumps({"mission": doc})
    )
    check = r.json()
    assert r.status_code == 200 and check["valid"] is False, check
    assert any(p.startswith(f"steps.2.velocity.{step}") for p in check["problems"]), check


def test_the_uploaded_mission_is_the_validated_document(
    live: LiveStation, vehicle: SyntheticVehicle
):
    doc = json.loads(json.dumps(SQUARE))
    doc["steps"][2]["vx"] = 0  # an int where a float goes: accepted, forwarded as 0.0
    r = httpx.post(
        f"{live.http}/api/vehicles/sim1/mission",
        headers=OP_HEADERS,
        json={"mission_id": "sq", "mission": doc},
        timeout=10,
    )
    assert r.status_code == 200 and r.json()["ok"], r.text
    sent = vehicle.commands[-1].body.mission  # type: ignore[union-attr]
    assert sent == Mission.model_validate(doc).model_dump(mode="json")
    turn = next(i for i, st in enumerate(doc["steps"]) if st["type"] == "turn")
    assert "rate_deg_s" not in doc["steps"][turn] and sent["steps"][turn]["rate_deg_s"] == 30.0


# ---- files ----------------------------------------------------------------------------------
def test_a_world_readable_tokens_file_is_made_private(tmp_path: Path, caplog):
    path = tmp_path / "tokens.toml"
    path.write_text(TOKENS_TEXT)
    os.chmod(path, 0o644)
    settings = make_settings(tmp_path, operator_token=None, viewer_token=None)
    with caplog.at_level("WARNING"):
        create_app(settings)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert "tokens.toml was mode 0644" in caplog.text


def test_a_broken_custom_profile_is_listed_as_broken(client: TestClient, tmp_path: Path):
    folder = tmp_path / "profiles"
    folder.mkdir()
    (folder / "bad.toml").write_text("name = [unclosed\n")
    r = client.get("/api/profiles", headers=VIEW_HEADERS)
    assert r.status_code == 200
    bad = [p for p in r.json() if p["name"] == "bad"]
    assert bad == [
        {"name": "bad", "source": "custom", "update_rate_hz": None, "model": None, "valid": False}
    ]
    shown = client.get("/api/profiles/bad", headers=VIEW_HEADERS).json()
    assert shown["valid"] is False and "not valid TOML" in shown["problems"][0]
    os.symlink("/dev/zero", folder / "zero.toml")  # would be read forever
    (folder / "binary.toml").write_bytes(b"\xff\xfe\x00name")
    r = client.get("/api/profiles", headers=VIEW_HEADERS)
    listed = {p["name"]: p["valid"] for p in r.json()}
    assert listed["zero"] is False and listed["binary"] is False
    shown = client.get("/api/profiles/zero", headers=VIEW_HEADERS).json()
    assert "not a regular file" in shown["problems"][0]


def test_saving_a_profile_replaces_the_file_atomically(client: TestClient, tmp_path: Path):
    data = load_profile("40hz").to_toml_dict() | {"name": "mine"}
    assert client.put("/api/profiles/mine", headers=OP_HEADERS, json=data).status_code == 200
    path = tmp_path / "profiles" / "mine.toml"
    before = path.stat().st_ino
    assert client.put("/api/profiles/mine", headers=OP_HEADERS, json=data).status_code == 200
    assert path.stat().st_ino != before  # a new file renamed over the old, never truncated
    assert sorted(p.name for p in path.parent.iterdir()) == ["mine.toml"]


def test_a_failed_atomic_write_keeps_the_old_file(tmp_path: Path):
    path = tmp_path / "f.toml"
    write_atomic(path, "old = 1\n")
    with pytest.raises(UnicodeEncodeError):
        write_atomic(path, "new = '\udc80'\n")  # cannot be encoded: fails mid-write
    assert path.read_text() == "old = 1\n"
    assert [p.name for p in tmp_path.iterdir()] == ["f.toml"]


def test_agent_key_on_its_own_does_not_open_rest(client: TestClient):
    r = client.get("/api/vehicles", headers={"Authorization": f"Bearer {AGENT}"})
    assert r.status_code == 401


# ---- serving --------------------------------------------------------------------------------
def test_dashboard_and_api_carry_security_headers(client: TestClient):
    page = client.get("/")
    csp = page.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "frame-ancestors 'none'" in csp
    assert "'unsafe-inline'" not in csp and "'sha256-" in csp  # the import map, by its hash
    for r in (page, client.get("/api/auth", headers=VIEW_HEADERS), client.get("/nope")):
        assert r.headers["x-frame-options"] == "DENY"
        assert r.headers["referrer-policy"] == "no-referrer"
        assert r.headers["x-content-type-options"] == "nosniff"


def test_import_map_hash_matches_the_page(client: TestClient):
    import base64
    import hashlib
    import re

    page = client.get("/").text
    body = re.search(r'<script type="importmap">(.*?)</script>', page, re.S)
    assert body is not None
    digest = base64.b64encode(hashlib.sha256(body.group(1).encode()).digest()).decode()
    assert f"'sha256-{digest}'" in client.get("/").headers["content-security-policy"]


def test_api_docs_page_is_off_by_default(client: TestClient, tmp_path: Path):
    assert client.get("/docs").status_code == 404
    assert client.get("/openapi.json").status_code == 200  # the schema holds no data
    with TestClient(create_app(make_settings(tmp_path / "d", docs=True))) as c:
        assert c.get("/docs").status_code == 200


def test_binding_beyond_loopback_without_tls_warns(tmp_path: Path):
    for host in ("0.0.0.0", "192.168.1.20", "::", "gs.example"):
        warning = make_settings(tmp_path, host=host).exposure_warning()
        assert warning is not None and "without TLS" in warning and host in warning
    for host in ("127.0.0.1", "127.0.0.2", "::1", "localhost"):
        assert make_settings(tmp_path, host=host).exposure_warning() is None
    pem = tmp_path / "c.pem"
    tls = make_settings(tmp_path, host="0.0.0.0", certfile=pem, keyfile=pem)
    assert tls.exposure_warning() is None
    with pytest.raises(Exception, match="give both"):
        make_settings(tmp_path, certfile=pem)


def test_disconnected_vehicles_expire(tmp_path: Path):

    gen = serve(create_app(make_settings(tmp_path, vehicle_expiry_s=0.5)))
    live = next(gen)
    try:
        link = GroundStationLink(live.agent_url, "v3", agent_key("v3"), Ack.success)
        link.start()
        assert link.wait_connected(5)
        link.stop()
        get = lambda path: httpx.get(f"{live.http}{path}", headers=VIEW_HEADERS)  # noqa: E731
        wait_for(lambda: get("/api/vehicles").json()[0]["connected"] is False)
        time.sleep(0.3)
        assert [v["vehicle_id"] for v in get("/api/vehicles").json()] == ["v3"]  # still shown
        wait_for(lambda: get("/api/vehicles").json() == [], 3)
        assert get("/api/vehicles/v3").status_code == 404
    finally:
        gen.close()


# ---- slow consumers, caps, 3D-view sessions -------------------------------------------------
def test_idle_streams_are_capped_per_token_and_never_delay_a_healthy_one(tmp_path: Path):
    """40 never-reading viewer streams beside an agent sending 32 kB heatmaps: only the
    token's cap (8) gets in, and the operator's browser still gets every frame in order."""
    gen = serve(create_app(make_settings(tmp_path, streams_per_token=8, browser_queue=16)))
    live = next(gen)
    link = GroundStationLink(
        live.agent_url, "fast", agent_key("fast"), Ack.success, queue_size=4096
    )
    link.start()
    socks = []
    try:
        assert link.wait_connected(5)
        admitted = 0
        for _ in range(40):
            sock, ok = frozen_stream(live.port, "fast", VIEWER)
            socks.append(sock)
            admitted += ok
        assert admitted == 8
        healthy = connect(
            f"ws://127.0.0.1:{live.port}/api/vehicles/fast/stream",
            subprotocols=["bearer", OPERATOR],  # type: ignore[list-item]
            max_size=None,
        )
        assert json.loads(healthy.recv(timeout=5))["type"] == "link"
        wait_for(lambda: live.station.hub.subscribers("fast") == 9)
        n = 300
        got = relay_heatmaps(link, healthy, n, gap_s=0.003, timeout_s=20, seed=2)
        healthy.close()
        assert got == list(range(n)) and link.stats()["dropped"] == 0
        assert live.station.hub.dropped("fast") > 0  # the idle ones lost frames, alone
    finally:
        for sock in socks:
            sock.close()
        link.stop()
        gen.close()


def test_a_closed_stream_frees_its_slot(tmp_path: Path):
    gen = serve(create_app(make_settings(tmp_path, streams_per_token=2)))
    live = next(gen)
    try:
        a, ok_a = frozen_stream(live.port, "x", VIEWER)
        b, ok_b = frozen_stream(live.port, "x", VIEWER)
        c, ok_c = frozen_stream(live.port, "x", VIEWER)
        assert (ok_a, ok_b, ok_c) == (True, True, False)
        a.close()
        wait_for(lambda: sum(live.station.streams.values()) == 1)
        d, ok_d = frozen_stream(live.port, "x", VIEWER)
        assert ok_d
        for s in (b, c, d):
            s.close()
    finally:
        gen.close()


def test_viz_sessions_are_bounded_per_token(tmp_path: Path):

    gen = serve(create_app(make_settings(tmp_path, viser=True, viser_port=0)))
    live = next(gen)
    try:
        with httpx.Client(base_url=live.http) as operator:
            assert operator.post("/api/viz/session", headers=OP_HEADERS).status_code == 204
            assert operator.get("/viz/").status_code == 200
            with httpx.Client(base_url=live.http) as viewer:
                for _ in range(300):  # a viewer trying to log everyone out
                    assert viewer.post("/api/viz/session", headers=VIEW_HEADERS).status_code == 204
                assert viewer.get("/viz/").status_code == 200  # its newest session lives
            assert operator.get("/viz/").status_code == 200  # the operator's too
        sizes = sorted(len(v) for v in live.station.viz_sessions.values())
        assert sizes == [1, 64]
    finally:
        gen.close()
