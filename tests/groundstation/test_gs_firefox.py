"""The dashboard in Debian's headless Firefox ESR, driven over WebDriver BiDi (``bidi.py``),
against a real uvicorn station and the synthetic vehicle speaking the real protocol.

Skipped with the reason when firefox-esr is missing (the Makefile's test target installs it).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from bidi import FIREFOX, Firefox
from gs_helpers import AGENT, OPERATOR, LiveStation, make_settings, serve
from gs_vehicle import SyntheticVehicle, connected_vehicle

from groundstation.app import create_app
from groundstation.security import Tokens
from onboard_agent.protocol import Event

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        FIREFOX is None, reason="firefox-esr not installed (apt-get install -y firefox-esr)"
    ),
]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStation]:
    yield from serve(create_app(make_settings(tmp_path_factory.mktemp("gs"))))


@pytest.fixture(scope="module")
def vehicle(live: LiveStation) -> Iterator[SyntheticVehicle]:
    yield from connected_vehicle(live.agent_url, AGENT)


@pytest.fixture(scope="module")
def firefox(live: LiveStation, vehicle: SyntheticVehicle) -> Iterator[Firefox]:
    with Firefox() as ff:
        ff.navigate(f"{live.http}/#token={OPERATOR}")
        ff.wait_for("document.body.dataset.ready === '1'", timeout=20)
        yield ff
        assert ff.errors == [], ff.errors


def text(ff: Firefox, selector: str) -> str:
    return str(ff.evaluate(f"document.querySelector({selector!r}).textContent.trim()"))


def test_firefox_shows_live_telemetry(firefox: Firefox):
    ff = firefox
    assert int(ff.version.split(".")[0]) >= 115
    for canvas in ("#hm-down_x", "#hm-down_y", "#hm-front"):
        ff.wait_for(f"Number(document.querySelector('{canvas}').dataset.frames) > 10")
    assert "token" not in ff.url()
    width, height, spread = ff.evaluate("""(() => {
        const c = document.querySelector('#hm-down_x');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let lo = 255, hi = 0;
        for (let i = 1; i < d.length; i += 4) { lo = Math.min(lo, d[i]); hi = Math.max(hi, d[i]); }
        return [c.width, c.height, hi - lo];
    })()""")
    assert (width, height) == (24, 24) and spread > 100
    for plot in ("flow", "velocity", "altitude", "obstacles", "latency"):
        ff.wait_for(f"Number(document.querySelector('#plot-{plot}').dataset.points) > 5")
    ff.wait_for("document.querySelector('#st-mode').textContent.trim() === 'POSCTL'")
    assert text(ff, "#st-aiding") == "flow, range, baro"
    assert text(ff, "#st-link") == "connected"


def test_firefox_profile_switch_round_trip(firefox: Firefox, vehicle: SyntheticVehicle):
    ff = firefox
    ff.evaluate("document.querySelector(\"#profile-buttons button[data-profile='50hz']\").click()")
    ff.wait_for("document.querySelector('#profile-detail').dataset.profile === '50hz'")
    ff.wait_for(
        "document.querySelector('#profile-detail table')?.textContent.includes('down v_max')"
    )
    ff.evaluate("document.querySelector('#profile-switch').click()")
    ff.wait_for(
        "document.querySelector('#profile-result').textContent.trim() === "
        "'switched to 50hz in 12.5 ms'"
    )
    assert vehicle.profile == "50hz"
    ff.wait_for("document.querySelector('#st-profile').textContent.trim() === '50hz'")
    ff.wait_for("document.querySelector('#event-log').textContent.includes('profile_switch ok')")


def test_firefox_screenshot(firefox: Firefox):
    """A picture of the page as Firefox renders it, for a person to look at."""
    import base64

    shot = firefox.command("browsingContext.captureScreenshot", {"context": firefox.context})
    out = Path(__file__).resolve().parents[1] / "artifacts" / "dashboard-firefox.png"
    out.parent.mkdir(exist_ok=True)
    out.write_bytes(base64.b64decode(shot["data"]))
    assert out.stat().st_size > 10_000


# ---- issue 25: the operator's dashboard ------------------------------------------------------
def js_click(ff: Firefox, selector: str) -> None:
    ff.evaluate(f"document.querySelector({selector!r}).click()")


def test_firefox_injected_failsafe_raises_a_banner(firefox: Firefox, vehicle: SyntheticVehicle):
    ff = firefox
    vehicle.link.send(Event(t=time.time(), level="critical", source="failsafe",
                            text="STOP: PX4 link lost"))
    ff.wait_for("!document.querySelector('#alert-banner').hidden && "
                "document.querySelector('#alert-banner').dataset.severity === 'critical'", 15)
    assert "PX4 link lost" in text(ff, "#alert-text")
    js_click(ff, "#alert-ack")
    ff.wait_for("document.querySelector(\"#alert-list li[data-key='failsafe:failsafe']\")"
                ".classList.contains('acked')", 15)


def test_firefox_map_shows_the_vehicle_moving(firefox: Firefox):
    ff = firefox
    ff.wait_for("Number(document.querySelector('#map').dataset.poses) > 5", 15)
    first = ff.evaluate("document.querySelector('#map').dataset.vehicle")
    ff.wait_for(f"document.querySelector('#map').dataset.vehicle !== {first!r}", 15)


def test_firefox_hover_shows_a_value(firefox: Firefox):
    ff = firefox
    ff.wait_for("Number(document.querySelector('#plot-altitude').dataset.points) > 20", 15)
    x, y = ff.evaluate("""(() => { const o = document.querySelector('#plot-altitude .u-over');
        o.scrollIntoView({block: 'center'}); const r = o.getBoundingClientRect();
        return [r.right - 20, r.top + r.height / 2]; })()""")
    ff.pointer_move(x, y)
    ff.wait_for("document.querySelectorAll('#plot-altitude .u-legend .u-series')[1]"
                ".querySelector('.u-value').textContent === '1.50 m'", 15)


def test_firefox_mission_runs_pauses_resumes_and_finishes(firefox: Firefox,
                                                         vehicle: SyntheticVehicle):
    ff = firefox
    ff.evaluate("document.querySelector('#step-type').value = 'hover'")
    for _ in range(5):
        js_click(ff, "#step-add")
    js_click(ff, "#mission-upload")
    ff.wait_for("document.querySelector('#mission-result').textContent === "
                "'uploaded dashboard (10 steps)'", 15)
    state = "document.querySelector('#mission-state').dataset.state"
    js_click(ff, "#mission-start")
    ff.wait_for(f"{state} === 'running'", 15)
    js_click(ff, "#mission-pause")
    ff.wait_for(f"{state} === 'paused' && !document.querySelector('#mission-resume').disabled", 15)
    js_click(ff, "#mission-resume")
    ff.wait_for(f"{state} === 'running'", 15)
    ff.wait_for(f"{state} === 'done'", 30)
    bar = ff.evaluate("[document.querySelector('#mission-bar').value, "
                      "document.querySelector('#mission-bar').max]")
    assert bar == [10, 10]
    js_click(ff, "#mission-reset")


def test_firefox_no_horizontal_overflow_at_390_and_1440(firefox: Firefox):
    ff = firefox
    try:
        for width, height in ((390, 844), (1440, 900)):
            ff.set_viewport(width, height)
            ff.wait_for(f"innerWidth === {width}", 15)
            ff.wait_for("new Promise((ok) => requestAnimationFrame(() => requestAnimationFrame("
                        "() => ok(true))))")  # the layout settled
            wide = ff.evaluate("""(() => {
                const w = document.documentElement.clientWidth, out = [];
                for (const el of document.querySelectorAll('header *, main *')) {
                  const r = el.getBoundingClientRect();
                  const out_ = r.right > w + 0.5 || r.left < -0.5;
                  if (r.width && out_) out.push(el.tagName + '#' + el.id);
                }
                return [document.documentElement.scrollWidth, w, out.slice(0, 8)];
            })()""")
            assert wide[0] <= wide[1] and wide[2] == [], (width, wide)
            boxes = ff.evaluate("""['#abort-btn', '#land-btn'].map((s) => {
                const r = document.querySelector(s).getBoundingClientRect();
                return [r.left, r.top, r.right, r.bottom]; })""")
            for left, top, right, bottom in boxes:
                assert left >= 0 and right <= wide[1] and top >= 0 and bottom <= height, boxes
    finally:
        ff.set_viewport(1500, 1300)


def test_firefox_stale_token_opens_the_login(firefox: Firefox, live: LiveStation):
    """Last in this module: the station's tokens change under the open tab."""
    ff = firefox
    ff.wait_for("Number(document.body.dataset.polls) >= 1", 15)
    polls = ff.evaluate("document.body.dataset.polls")
    ff.wait_for(f"document.body.dataset.polls !== {polls!r}", 15)
    old = live.station.tokens
    live.station.tokens = Tokens("new-operator-token-0123456789", "new-viewer-token-0123456789")
    try:
        ff.wait_for("document.querySelector('#login').open", 15)
        assert "no longer accepts this token" in text(ff, "#login-error")
        assert ff.errors == []
    finally:
        live.station.tokens = old
