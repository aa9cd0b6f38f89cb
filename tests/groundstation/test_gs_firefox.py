"""The dashboard in Debian's headless Firefox ESR, driven over WebDriver BiDi (``bidi.py``),
against a real uvicorn station and the synthetic vehicle speaking the real protocol.

Skipped with the reason when firefox-esr is missing (the Makefile's test target installs it).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from bidi import FIREFOX, Firefox
from gs_helpers import AGENT, OPERATOR, LiveStation, make_settings, serve
from gs_vehicle import SyntheticVehicle, connected_vehicle

from groundstation.app import create_app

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
