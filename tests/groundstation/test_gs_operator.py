"""The dashboard as an operator uses it (issue 25), in Debian's headless Chromium against a
real uvicorn station and the synthetic vehicle (real protocol through GroundStationLink):
alerts, the map, missions with pause / resume and a true progress bar, plot hover and live
zoom, a stale token, the phone and desktop layouts, the tuner's limits, themes.

Every wait is on a DOM condition with a generous timeout (no fixed sleeps), and every tab
must end with no console error, page error or failed request.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from gs_browser import ARTIFACTS, CHROMIUM_MARKS, Page, launch_chromium, wait_js
from gs_helpers import AGENT, OPERATOR, LiveStation, make_settings, serve
from gs_vehicle import STEP_S, SyntheticVehicle, connected_vehicle

from groundstation.app import create_app
from groundstation.security import Tokens
from onboard_agent.protocol import Event

pytestmark = CHROMIUM_MARKS
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is missing")
expect = sync_api.expect
expect.set_options(timeout=15_000)  # generous: the CI machine may be loaded


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStation]:
    yield from serve(create_app(make_settings(tmp_path_factory.mktemp("gs"))))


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


def send_event(vehicle: SyntheticVehicle, level: str, source: str, text: str) -> None:
    vehicle.link.send(Event(t=time.time(), level=level, source=source, text=text))  # type: ignore[arg-type]


def test_an_injected_failsafe_raises_a_banner_until_acknowledged(page: Page, vehicle):  # type: ignore[no-untyped-def]
    pg = page.page
    banner = pg.locator("#alert-banner")
    send_event(vehicle, "warning", "mission", "failsafe: LAND: PX4 link lost for 1.2 s")
    expect(banner).to_be_visible(timeout=10_000)
    expect(banner).to_have_attribute("data-severity", "critical")
    expect(banner).to_contain_text("PX4 link lost")
    # a repeat counts up, it does not add a line
    send_event(vehicle, "warning", "mission", "failsafe: LAND: PX4 link lost for 2.0 s")
    expect(banner).to_contain_text("(×2)", timeout=10_000)
    row = pg.locator("#alert-list li[data-key='failsafe:mission']")
    expect(row).to_have_count(1)
    pg.locator("#alert-ack").click()
    expect(row).to_have_class(re.compile(r"\backed\b"))
    expect(banner).not_to_have_attribute("data-key", "failsafe:mission")
    # the event log: filters and de-duplication
    log = pg.locator("#event-log")
    expect(log.locator("li[data-source='mission']")).to_have_count(2)
    pg.locator("#event-level").select_option("warning")
    expect(log.locator("li[data-level='info']:visible")).to_have_count(0)
    expect(log.locator("li[data-source='mission']:visible")).to_have_count(2)
    pg.locator("#event-level").select_option("debug")
    send_event(vehicle, "info", "agent", "same line twice")
    send_event(vehicle, "info", "agent", "same line twice")
    repeated = log.locator("li", has_text="same line twice")
    expect(repeated).to_have_count(1, timeout=10_000)
    expect(repeated.locator(".repeat")).to_have_text("×2")
    pg.locator("#event-source").select_option("agent")
    expect(log.locator("li[data-source='avoidance']:visible")).to_have_count(0)


def test_the_map_shows_the_vehicle_moving(page: Page):
    pg = page.page
    wait_js(pg, "Number(document.querySelector('#map').dataset.poses) > 5", timeout=10_000)
    first = pg.eval_on_selector("#map", "c => [c.dataset.vehicle, c.toDataURL()]")
    wait_js(pg, f"document.querySelector('#map').dataset.vehicle !== {first[0]!r}", timeout=10_000)
    second = pg.eval_on_selector("#map", "c => [c.dataset.vehicle, c.toDataURL()]")
    n0, e0 = map(float, first[0].split(","))
    n1, e1 = map(float, second[0].split(","))
    assert abs(n1 - n0) + abs(e1 - e0) > 0.01 and first[1] != second[1]
    number = r"-?\d+\.\d\d"
    expect(pg.locator("#st-position")).to_have_text(re.compile(rf"^{number} / {number} / 1\.50$"))
    expect(pg.locator("#st-attitude")).to_have_text(re.compile(r"^0\.0 / 0\.0 / -?\d+\.\d$"))
    # the agent's remembered obstacle points (its avoidance memory) are drawn
    wait_js(pg, "Number(document.querySelector('#map').dataset.points) === 9", timeout=10_000)
    # dragging pans the map and stops following the vehicle
    box = pg.locator("#map").bounding_box()
    assert box is not None
    pg.mouse.move(box["x"] + 100, box["y"] + 100)
    pg.mouse.down()
    pg.mouse.move(box["x"] + 160, box["y"] + 140, steps=4)
    pg.mouse.up()
    expect(pg.locator("#map-follow")).not_to_be_checked()
    pg.locator("#map-follow").check()


def test_mission_runs_pauses_resumes_and_finishes_with_a_true_progress_bar(page: Page, vehicle):  # type: ignore[no-untyped-def]
    pg = page.page
    state, bar = pg.locator("#mission-state"), pg.locator("#mission-bar")
    pg.locator("#step-type").select_option("hover")
    for _ in range(5):  # 10 steps of STEP_S each: time enough to pause and resume
        pg.locator("#step-add").click()
    pg.locator("#mission-upload").click()
    expect(pg.locator("#mission-result")).to_have_text("uploaded dashboard (10 steps)")
    pg.locator("#mission-start").click()
    expect(state).to_have_attribute("data-state", "running", timeout=10_000)
    expect(pg.locator("#mission-start")).to_be_disabled()
    # the draft as uploaded is the mission that runs: its step is highlighted
    wait_js(pg, "document.querySelector('#steps').dataset.highlight !== ''", timeout=10_000)
    pg.locator("#mission-pause").click()
    expect(state).to_have_attribute("data-state", "paused", timeout=10_000)
    expect(pg.locator("#mission-resume")).to_be_enabled()
    expect(pg.locator("#mission-pause")).to_be_disabled()
    assert vehicle.mission_state == "paused"
    pg.locator("#mission-resume").click()
    expect(state).to_have_attribute("data-state", "running", timeout=10_000)
    assert vehicle.commands[-1].body.kind == "mission_start"  # resume = start a paused one
    # an edited draft is no longer the running mission: no highlight on it
    pg.locator("#steps input[aria-label='hover duration_s']").first.fill("3")
    wait_js(pg, "document.querySelector('#steps').dataset.highlight === ''", timeout=5_000)
    expect(state).to_have_attribute("data-state", "done", timeout=10_000 + 10_000 * STEP_S)
    expect(state).to_have_text("done — dashboard, all 10 steps")
    assert bar.get_attribute("value") == bar.get_attribute("max") == "10"
    expect(pg.locator("#mission-start")).to_be_enabled()
    # the draft survives a reload
    pg.reload()
    wait_js(pg, "document.body.dataset.ready === '1'", timeout=15_000)
    expect(pg.locator("#steps li")).to_have_count(10)
    expect(pg.locator("#steps input[aria-label='hover duration_s']").first).to_have_value("3")
    pg.locator("#mission-reset").click()
    expect(pg.locator("#steps li")).to_have_count(5)


def test_land_asks_first_and_has_a_shortcut(page: Page, vehicle):  # type: ignore[no-untyped-def]
    pg = page.page
    sent = len(vehicle.commands)
    pg.locator("#land-btn").click()
    expect(pg.locator("#confirm")).to_be_visible()
    pg.keyboard.press("Escape")
    expect(pg.locator("#confirm")).to_be_hidden()
    assert len(vehicle.commands) == sent  # nothing sent without a confirmation
    pg.locator("h1").click()  # focus outside any form field
    pg.keyboard.press("Shift+L")
    expect(pg.locator("#confirm-title")).to_have_text("LAND")
    pg.keyboard.press("Enter")
    expect(pg.locator("#mission-result")).to_have_text("landing", timeout=10_000)
    assert vehicle.commands[-1].body.kind == "land"
    pg.keyboard.press("Shift+A")
    expect(pg.locator("#confirm-title")).to_have_text("ABORT MISSION")
    pg.keyboard.press("Escape")


def test_hover_shows_values_and_zoom_works_while_live(page: Page):
    pg = page.page
    wait_js(pg, "Number(document.querySelector('#plot-altitude').dataset.points) > 20")
    over = pg.locator("#plot-altitude .u-over")
    box = over.bounding_box()
    assert box is not None
    pg.mouse.move(box["x"] + box["width"] - 20, box["y"] + box["height"] / 2)
    value = pg.locator("#plot-altitude .u-legend .u-series").nth(1).locator(".u-value")
    expect(value).to_have_text(re.compile(r"^1\.50 m$"), timeout=5_000)
    # the y axis has several ticks (a flat 1.5 m once showed one label, "1.29")
    assert int(pg.locator("#plot-altitude").get_attribute("data-yticks")) >= 3
    # drag-zoom while live: the view keeps its span and moves on with the data
    pg.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + 20)
    pg.mouse.down()
    pg.mouse.move(box["x"] + box["width"] * 0.8, box["y"] + 20, steps=5)
    pg.mouse.up()
    view = pg.locator("#plot-altitude")
    wait_js(pg, "document.querySelector('#plot-altitude').dataset.view !== 'live'", timeout=5_000)
    frm, to = map(float, view.get_attribute("data-view").split(","))
    assert 5 < frm - to < 12
    points = int(view.get_attribute("data-points"))
    wait_js(pg, f"Number(document.querySelector('#plot-altitude').dataset.points) !== {points}")
    over.dblclick()
    expect(view).to_have_attribute("data-view", "live")
    # the latency plot: link age on its own right-hand axis
    assert pg.locator("#plot-latency .u-axis").count() == 3


def test_heatmaps_have_colour_bars_and_ticks(page: Page):
    pg = page.page
    wait_js(pg, "document.querySelectorAll('.cbar').length === 3", timeout=10_000)
    front = pg.locator("#hm-front").locator("xpath=..")
    expect(front.locator(".ticks-x span").first).to_have_text("-45")
    expect(front.locator(".ticks-y span").last).to_have_text("0")
    expect(pg.locator(".front .cbar span").first).to_have_text("0")


def test_tuner_checks_every_limit_before_apply(page: Page, vehicle):  # type: ignore[no-untyped-def]
    pg = page.page
    apply = pg.locator("#tuner-apply")
    # the tuner has followed the vehicle to its active profile before the edit starts
    expect(pg.locator("#st-profile")).to_have_text("40hz", timeout=10_000)
    expect(pg.locator("#tuner-name")).to_have_value("40hz-tuned", timeout=10_000)
    expect(pg.locator("#tuner-result")).to_have_text("valid", timeout=10_000)
    expect(apply).to_be_enabled()
    t_int = pg.locator("#tune-flow-integration_time_ms")
    t_int.fill("1000")  # once accepted and applied
    expect(pg.locator("#tuner-problems")).to_contain_text("EKF2_DELAY_MAX")
    expect(t_int).to_have_class(re.compile(r"\binvalid\b"))
    expect(apply).to_be_disabled()
    expect(pg.locator("#tuner-save")).to_be_disabled()
    t_int.fill("75")  # the 40hz profile's
    expect(pg.locator("#tuner-result")).to_have_text("valid")
    slope = pg.locator("#tune-down-slope_mhz_us")
    slope.fill("500")  # a board limit, named by its TI cfg parameter (freqSlopeConst)
    expect(slope).to_have_class(re.compile(r"\binvalid\b"))
    expect(apply).to_be_disabled()
    slope.fill("60")
    expect(pg.locator("#tuner-result")).to_have_text("valid")
    pg.locator("#tune-obstacle-diagonal_loading").fill("0.02")
    expect(pg.locator("#tuner-result")).to_have_text("valid")
    expect(apply).to_be_enabled()
    apply.click()
    expect(pg.locator("#tuner-result")).to_contain_text("applied", timeout=10_000)
    assert vehicle.profile_modified
    expect(pg.locator("#st-profile")).to_have_text(re.compile(r"^\d+hz \(modified\)$"),
                                                   timeout=30_000)
    # a shipped profile switched to is itself again
    pg.locator("#profile-buttons button[data-profile='40hz']").click()
    expect(pg.locator("#profile-detail")).to_have_attribute("data-profile", "40hz")
    pg.locator("#profile-switch").click()
    expect(pg.locator("#st-profile")).to_have_text("40hz", timeout=10_000)


def test_light_and_dark_theme(page: Page):
    pg = page.page
    before = pg.evaluate("document.documentElement.dataset.theme")
    bg = pg.evaluate("getComputedStyle(document.body).backgroundColor")
    pg.locator("#theme-btn").click()
    other = "dark" if before == "light" else "light"
    expect(pg.locator("html")).to_have_attribute("data-theme", other)
    assert pg.evaluate("getComputedStyle(document.body).backgroundColor") != bg
    pg.reload()
    wait_js(pg, "document.body.dataset.ready === '1'", timeout=15_000)
    expect(pg.locator("html")).to_have_attribute("data-theme", other)  # remembered


@pytest.mark.parametrize("width, height", [(390, 844), (1440, 900)])
def test_no_horizontal_overflow_and_abort_land_visible(browser, live, vehicle, width, height):  # type: ignore[no-untyped-def]
    p = Page(browser, live, OPERATOR, viewport=(width, height))
    pg = p.page
    try:
        wait_js(pg, "Number(document.querySelector('#hm-front').dataset.frames) > 3")
        wait_js(pg, "Number(document.querySelector('#plot-latency').dataset.points) > 5")
        wide = pg.evaluate("""() => {
            const w = document.documentElement.clientWidth, out = [];
            for (const el of document.querySelectorAll('header *, main *')) {
              const r = el.getBoundingClientRect();
              const off = r.right > w + 0.5 || r.left < -0.5;
              if (r.width && off) out.push(`${el.tagName}#${el.id} ${r.left}..${r.right}`);
            }
            return [document.documentElement.scrollWidth, w, out.slice(0, 8)];
        }""")
        assert wide[0] <= wide[1] and wide[2] == [], wide
        ARTIFACTS.mkdir(exist_ok=True)
        pg.screenshot(path=str(ARTIFACTS / f"dashboard-{width}.png"), full_page=True)
        for y in (0, 2000):  # ABORT and LAND stay in view while scrolling
            pg.evaluate(f"scrollTo(0, {y})")
            for sel in ("#abort-btn", "#land-btn"):
                box = pg.locator(sel).bounding_box()
                assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, sel
                assert box["y"] >= 0 and box["y"] + box["height"] <= height, (sel, y, box)
    finally:
        p.close()
    assert p.problems == []


def test_a_stale_token_opens_the_login_with_an_empty_console(browser, tmp_path: Path):  # type: ignore[no-untyped-def]
    """The station restarts with new tokens (here: its tokens replaced in place): the open tab
    stops polling and asks for a token, without a failed request or a console message; the
    new token works, and a new #token= link in the same tab is used at once."""
    for live in serve(create_app(make_settings(tmp_path))):
        for _ in connected_vehicle(live.agent_url, AGENT):
            p = Page(browser, live, OPERATOR)
            pg = p.page
            try:
                wait_js(pg, "Number(document.body.dataset.polls) >= 2", timeout=15_000)
                polls = pg.evaluate("document.body.dataset.polls")
                wait_js(pg, f"document.body.dataset.polls !== {polls!r}", timeout=10_000)
                new = Tokens("new-operator-token-0123456789", "new-viewer-token-0123456789")
                live.station.tokens = new  # right after a poll ended: nothing is in flight
                expect(pg.locator("#login")).to_be_visible(timeout=10_000)
                expect(pg.locator("#login-error")).to_contain_text("no longer accepts this token")
                stopped = pg.evaluate("document.body.dataset.polls")
                assert pg.evaluate("localStorage.getItem('batmobility.token')") is None
                time.sleep(3.5)  # one poll period: the stopped tab asks the station nothing
                assert pg.evaluate("document.body.dataset.polls") == stopped
                assert p.console == [] and p.problems == []
                pg.locator("#token-input").fill(new.viewer)
                pg.locator("#login-form button").click()
                wait_js(pg, "document.body.dataset.ready === '1' && "
                        "document.querySelector('#role-badge').textContent === 'viewer'",
                        timeout=15_000)
                pg.evaluate(f"location.hash = '#token={new.operator}'")
                wait_js(pg, "document.body.dataset.ready === '1' && "
                        "document.querySelector('#role-badge').textContent === 'operator'",
                        timeout=15_000)
                assert "token" not in pg.url
            finally:
                p.close()
            assert p.problems == [], p.problems
