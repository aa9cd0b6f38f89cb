"""Adaptive profile selection through the station: ``POST /api/vehicles/{id}/profile/auto``
(on / off / pin) relayed as ``profile_auto`` to the synthetic vehicle over the real link, and
the dashboard's auto control showing the switch event with its reason (headless Chromium;
skipped with the reason like test_gs_browser.py when it is missing)."""

from __future__ import annotations

import shutil

import httpx
import pytest
from gs_helpers import OP_HEADERS, OPERATOR, VIEW_HEADERS, LiveStation
from gs_vehicle import SyntheticVehicle
from helpers import wait_for

URL = "/api/vehicles/sim1/profile/auto"


def post(live: LiveStation, body: object, headers: dict[str, str] = OP_HEADERS) -> httpx.Response:
    return httpx.post(f"{live.http}{URL}", json=body, headers=headers)


def test_pin_on_off_round_trip(live: LiveStation, vehicle: SyntheticVehicle):
    r = post(live, {"mode": "pin", "profile": "50hz"})
    assert r.status_code == 200 and r.json()["ok"], r.text
    assert vehicle.profile == "50hz" and vehicle.profile_mode == "manual"
    ack = post(live, {"mode": "on"}).json()
    # the vehicle cruises at 0.8 m/s: the real policy leaves 50 Hz for the cruise preference
    assert ack["ok"] and ack["detail"]["mode"] == "auto" and ack["detail"]["profile"] == "15hz"
    assert "cruise at 0.80 m/s" in ack["detail"]["reason"]
    assert vehicle.commands[-1].body.kind == "profile_auto"
    # a manual switch while auto is on is refused with the reason
    r = httpx.post(f"{live.http}/api/vehicles/sim1/profile", json={"profile": "50hz"},
                   headers=OP_HEADERS)
    assert r.json()["ok"] is False and "profile auto is on" in r.json()["reason"]

    def state() -> dict[str, object]:
        body = httpx.get(f"{live.http}/api/vehicles/sim1", headers=VIEW_HEADERS).json()
        return body["latest"].get("state") or {}

    wait_for(lambda: state().get("profile_mode") == "auto")
    assert "15hz is preferred for cruise" in str(state()["profile_reason"])
    # in auto, a mission up to the fastest candidate's v_max (1.84 m/s) is accepted
    fast = {"name": "fast", "limits": {"max_speed_m_s": 1.8},
            "steps": [{"type": "takeoff", "altitude_m": 1.0},
                      {"type": "velocity", "vx": 1.7, "duration_s": 1.0}, {"type": "land"}]}
    up = httpx.post(f"{live.http}/api/vehicles/sim1/mission", headers=OP_HEADERS,
                    json={"mission_id": "fast", "mission": fast})
    assert up.status_code == 200 and up.json()["ok"], up.text
    assert post(live, {"mode": "off"}).json()["detail"]["mode"] == "manual"
    wait_for(lambda: state().get("profile_mode") == "manual")  # the station's view of it
    # pinned on 30hz: the same mission is refused (v_max 1.62 m/s)
    assert post(live, {"mode": "pin", "profile": "30hz"}).json()["ok"]
    wait_for(lambda: state().get("profile") == "30hz")
    up = httpx.post(f"{live.http}/api/vehicles/sim1/mission", headers=OP_HEADERS,
                    json={"mission_id": "fast", "mission": fast})
    assert up.status_code == 422 and "1.62" in up.text


@pytest.mark.parametrize("body, code", [
    ({"mode": "pin"}, 422),  # pin names a profile
    ({"mode": "on", "profile": "40hz"}, 422),  # on / off do not
    ({"mode": "pin", "profile": "99hz"}, 404),
    ({"mode": "sometimes"}, 422),
    ({"mode": "pin", "profile": "../etc"}, 422),
])
def test_bad_requests_are_refused_before_the_vehicle(live: LiveStation,
                                                     vehicle: SyntheticVehicle,
                                                     body: object, code: int):
    n = len(vehicle.commands)
    assert post(live, body).status_code == code
    assert len(vehicle.commands) == n


def test_viewer_cannot_change_the_mode(live: LiveStation, vehicle: SyntheticVehicle):
    assert post(live, {"mode": "on"}, VIEW_HEADERS).status_code == 403
    assert vehicle.profile_mode == "manual"


CHROMIUM = "/usr/bin/chromium"


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None,
                    reason=f"{CHROMIUM} not installed (apt-get install -y chromium)")
def test_dashboard_shows_the_auto_switch_and_its_reason(live: LiveStation,
                                                         vehicle: SyntheticVehicle):
    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is "
                                   "missing")
    from gs_browser import ARGS, wait_js

    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        problems: list[str] = []
        pg = browser.new_page(viewport={"width": 1500, "height": 1300})
        pg.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
        pg.goto(f"{live.http}/#token={OPERATOR}")
        wait_js(pg, "document.body.dataset.ready === '1'")
        expect = sync_api.expect
        # pin 50 Hz: select it, pin it
        pg.locator("#profile-buttons button[data-profile='50hz']").click()
        expect(pg.locator("#profile-detail")).to_have_attribute("data-profile", "50hz")
        pg.locator("#profile-pin").click()
        expect(pg.locator("#profile-auto-result")).to_have_text("pinned 50hz")
        expect(pg.locator("#st-profile")).to_have_text("50hz", timeout=5000)
        # auto on: the vehicle's policy switches, the event log says why, the panel too
        pg.locator("#profile-auto-on").click()
        expect(pg.locator("#profile-auto-result")).to_have_text("auto on")
        log = pg.locator("#event-log")
        expect(log).to_contain_text("[profile] auto 50hz -> 15hz: cruise at 0.80 m/s")
        expect(log).to_contain_text("15hz is preferred for cruise")
        expect(pg.locator("#profile-mode")).to_have_attribute("data-mode", "auto",
                                                              timeout=5000)
        expect(pg.locator("#profile-mode")).to_contain_text("cruise at 0.80 m/s")
        expect(pg.locator("#st-profile")).to_have_text("15hz", timeout=5000)
        # auto off: manual again
        pg.locator("#profile-auto-off").click()
        expect(pg.locator("#profile-mode")).to_have_attribute("data-mode", "manual",
                                                              timeout=5000)
        browser.close()
    assert problems == []
