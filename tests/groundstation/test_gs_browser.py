"""The dashboard in Debian's headless Chromium (Playwright), against a real uvicorn station
and the synthetic vehicle speaking the real protocol through GroundStationLink.

Skipped with the reason when /usr/bin/chromium or the playwright package is missing (the
Makefile's test target installs chromium). Screenshots go to tests/artifacts/.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from gs_browser import ARTIFACTS, CHROMIUM_MARKS, Page, launch_chromium, wait_js
from gs_helpers import AGENT, OPERATOR, VIEWER, LiveStation, agent_key, make_settings, serve
from gs_vehicle import SyntheticVehicle, connected_vehicle

from groundstation.app import create_app

pytestmark = CHROMIUM_MARKS
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is missing")


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStation]:
    settings = make_settings(tmp_path_factory.mktemp("gs"), viser=True, viser_port=0)
    yield from serve(create_app(settings))


@pytest.fixture(scope="module")
def vehicle(live: LiveStation) -> Iterator[SyntheticVehicle]:
    yield from connected_vehicle(live.agent_url, AGENT)


browser = pytest.fixture(scope="module")(launch_chromium)


@pytest.fixture
def page(browser, live, vehicle) -> Iterator[Page]:  # type: ignore[no-untyped-def]
    p = Page(browser, live, OPERATOR)
    yield p
    p.close()
    assert p.problems == []


def test_dashboard_shows_live_telemetry(page: Page, live: LiveStation):
    pg = page.page
    for canvas in ("#hm-down_x", "#hm-down_y", "#hm-front"):
        wait_js(
            pg,
            f"Number(document.querySelector('{canvas}').dataset.frames) > 10", timeout=10_000
        )
    # the token left the URL and the heatmaps really hold pixels (not a blank canvas)
    assert "token" not in pg.url
    spread = pg.evaluate("""() => {
        const c = document.querySelector('#hm-down_x');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let lo = 255, hi = 0;
        for (let i = 1; i < d.length; i += 4) { lo = Math.min(lo, d[i]); hi = Math.max(hi, d[i]); }
        return [c.width, c.height, hi - lo];
    }""")
    assert spread[:2] == [24, 24] and spread[2] > 100
    for plot in ("flow", "velocity", "altitude", "obstacles", "latency"):
        wait_js(
            pg,
            f"Number(document.querySelector('#plot-{plot}').dataset.points) > 5", timeout=5000
        )
    sync_api.expect(pg.locator("#st-mode")).to_have_text("POSCTL")
    sync_api.expect(pg.locator("#st-aiding")).to_have_text("flow, range, baro")
    sync_api.expect(pg.locator("#st-link")).to_have_text("connected")
    p_right = float(pg.locator("#sector-right").get_attribute("data-p"))
    assert p_right in (0.0, 0.9)  # the synthetic vehicle's right sector toggles 0 / 0.9
    sync_api.expect(pg.locator(".front .axes")).to_have_text("rows 0..3 m, cols -45..45 deg")
    sync_api.expect(pg.locator("#viz-link")).to_be_visible()
    ARTIFACTS.mkdir(exist_ok=True)
    pg.screenshot(path=str(ARTIFACTS / "dashboard.png"), full_page=True)


def test_profile_switch_round_trip(page: Page, vehicle: SyntheticVehicle):
    pg = page.page
    pg.locator("#profile-buttons button[data-profile='50hz']").click()
    sync_api.expect(pg.locator("#profile-detail")).to_have_attribute("data-profile", "50hz")
    sync_api.expect(pg.locator("#profile-detail table")).to_contain_text("down v_max")
    pg.locator("#profile-switch").click()
    sync_api.expect(pg.locator("#profile-result")).to_have_text("switched to 50hz in 12.5 ms")
    assert vehicle.profile == "50hz"
    sync_api.expect(pg.locator("#st-profile")).to_have_text("50hz", timeout=5000)
    sync_api.expect(pg.locator("#profile-buttons button.active")).to_have_text("50hz")
    sync_api.expect(pg.locator("#event-log")).to_contain_text("profile_switch ok")


def test_tuner_validates_inline(page: Page):
    pg = page.page
    sync_api.expect(pg.locator("#tuner-result")).to_have_text("valid")  # a profile is loaded
    # the tuner follows the vehicle's active profile until the operator edits it
    sync_api.expect(pg.locator("#st-profile")).to_have_text(re.compile(r"^\d+hz$"))
    active = pg.locator("#st-profile").text_content()
    sync_api.expect(pg.locator("#tuner-name")).to_have_value(f"{active}-tuned")
    pg.locator("#tune-flow-heatmap_rows").fill("999")
    sync_api.expect(pg.locator("#tuner-problems")).to_contain_text("flow.heatmap_rows")
    sync_api.expect(pg.locator("#tune-flow-heatmap_rows")).to_have_class("invalid")
    pg.locator("#tune-flow-heatmap_rows").fill("24")
    sync_api.expect(pg.locator("#tuner-result")).to_have_text("valid")


def test_mission_upload_start_abort(page: Page, vehicle: SyntheticVehicle):
    pg = page.page
    pg.locator("#mission-validate").click()
    sync_api.expect(pg.locator("#mission-result")).to_contain_text("valid: 5 steps")
    pg.locator("#mission-upload").click()
    sync_api.expect(pg.locator("#mission-result")).to_have_text("uploaded dashboard (5 steps)")
    pg.locator("#mission-start").click()
    sync_api.expect(pg.locator("#mission-state")).to_have_attribute("data-state", "running")
    assert vehicle.mission_state == "running"
    pg.locator("#abort-btn").click()  # the big header button asks first
    sync_api.expect(pg.locator("#confirm")).to_be_visible()
    pg.locator("#confirm-yes").click()
    sync_api.expect(pg.locator("#mission-result")).to_have_text("mission aborted")
    sync_api.expect(pg.locator("#mission-state")).to_have_attribute("data-state", "aborted")
    assert vehicle.mission_state == "aborted"
    assert [c.body.kind for c in vehicle.commands[-3:]] == [
        "mission_upload",
        "mission_start",
        "mission_abort",
    ]


def test_viewer_sees_but_cannot_command(browser, live, vehicle):  # type: ignore[no-untyped-def]
    p = Page(browser, live, VIEWER)
    try:
        sync_api.expect(p.page.locator("#role-badge")).to_have_text("viewer")
        for sel in ("#abort-btn", "#land-btn", "#mission-upload", "#rec-start"):
            assert p.page.locator(sel).is_disabled(), sel
        wait_js(
            p.page,
            "Number(document.querySelector('#hm-down_y').dataset.frames) > 5", timeout=10_000
        )
    finally:
        p.close()
    assert p.problems == []


def test_reconnects_after_agent_restart_and_reload(browser, live):  # type: ignore[no-untyped-def]
    first = SyntheticVehicle(live.agent_url, agent_key("sim2"), vehicle_id="sim2").start()
    assert first.link.wait_connected(5)
    p = Page(browser, live, OPERATOR)
    pg = p.page
    try:
        pg.locator("#vehicle-select").select_option("sim2")
        sync_api.expect(pg.locator("#link-badge")).to_have_text("sim2 connected")
        first.stop()
        sync_api.expect(pg.locator("#link-badge")).to_have_text("sim2 LOST", timeout=5000)
        second = SyntheticVehicle(live.agent_url, agent_key("sim2"), vehicle_id="sim2").start()
        try:
            sync_api.expect(pg.locator("#link-badge")).to_have_text(
                "sim2 connected", timeout=10_000
            )
            before = p.frames("#hm-down_x")
            wait_js(
            pg,
                f"Number(document.querySelector('#hm-down_x').dataset.frames) > {before + 10}",
                timeout=10_000,
            )
            pg.reload()
            wait_js(pg, "document.body.dataset.ready === '1'", timeout=10_000)
            sync_api.expect(pg.locator("#link-badge")).to_have_text("sim2 connected")
            wait_js(
            pg,
                "Number(document.querySelector('#hm-front').dataset.frames) > 3", timeout=10_000
            )
        finally:
            second.stop()
    finally:
        p.close()
    assert [x for x in p.problems if "1006" not in x] == []


def test_recording_from_the_dashboard(page: Page, live: LiveStation):
    pg = page.page
    pg.locator("#rec-name").fill("from-browser")
    pg.locator("#rec-start").click()
    sync_api.expect(pg.locator("#rec-result")).to_have_text("recording from-browser")
    time.sleep(0.5)
    pg.locator("#rec-stop").click()
    sync_api.expect(pg.locator("#rec-result")).to_have_text("stopped from-browser")
    row = pg.locator("#rec-list tbody tr", has_text="from-browser")
    sync_api.expect(row).to_be_visible(timeout=6000)
    with pg.expect_download() as dl:
        row.locator("button", has_text="download").click()
    path = dl.value.path()
    data = (live.station.recorder.path("from-browser")).read_bytes()
    assert Path(path).read_bytes() == data
    # open in rerun: a command with a link the viewer can fetch without a token
    row.locator("button.rerun").click()
    shown = f"rerun {live.http}/api/recordings/shared/"
    sync_api.expect(pg.locator("#rec-rerun")).to_contain_text(shown)
    url = pg.locator("#rec-rerun").text_content().split(" ", 1)[1]
    other = pg.context.browser.new_context()  # no token, no cookie: like the rerun viewer
    try:
        assert other.request.get(url).body() == data
    finally:
        other.close()


def test_wrong_token_asks_again(browser, live, vehicle):  # type: ignore[no-untyped-def]
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(f"{live.http}/#token=not-a-valid-token-at-all")
        sync_api.expect(page.locator("#login")).to_be_visible()
        sync_api.expect(page.locator("#login-error")).to_have_text("token not accepted")
        page.locator("#token-input").fill(VIEWER)
        page.locator("#login-form button").click()
        wait_js(page, "document.body.dataset.ready === '1'", timeout=10_000)
        sync_api.expect(page.locator("#role-badge")).to_have_text("viewer")
    finally:
        page.close()
    assert errors == []


def test_3d_view_through_the_authenticated_proxy(page: Page, live: LiveStation):
    """The dashboard's 3D-view link opens viser through /viz/ (cookie session); viser's own
    port listens on 127.0.0.1 only and the proxy refuses a browser without the cookie."""
    pg = page.page
    link = pg.locator("#viz-link")
    sync_api.expect(link).to_have_attribute("href", "/viz/")
    scene = live.station.scene
    before = len(scene.server.get_clients())
    with pg.context.expect_page() as opened:
        link.click()
    viz = opened.value
    viz.wait_for_load_state()
    deadline = time.monotonic() + 15
    while len(scene.server.get_clients()) <= before and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(scene.server.get_clients()) > before, "the viser client did not connect"
    viz.wait_for_selector("canvas", timeout=15_000)
    viz.screenshot(path=str(ARTIFACTS / "viz.png"))
    viz.close()
    other = page.page.context.browser.new_context()  # no cookie: refused, nothing proxied
    try:
        assert other.request.get(f"{live.http}/viz/").status == 401
    finally:
        other.close()
