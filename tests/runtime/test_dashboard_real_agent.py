"""The dashboard in Debian's headless Chromium against the REAL agent: the demo stack
(simulated PX4 and radars in their own process, the agent with the shipped models, a real
uvicorn station). Live heatmaps, a profile switch and a mission start / abort round-trip to
the running agent from the browser. Screenshot kept in tests/artifacts/.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from batmobility.demo import Demo, start_demo

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        "--disable-background-networking", "--disable-component-update", "--no-first-run",
        "--disable-sync", "--disable-quic"]
MODELS = Path(os.environ["BATMOBILITY_TEST_MODELS"]) if "BATMOBILITY_TEST_MODELS" in os.environ \
    else None

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None,
                       reason=f"{CHROMIUM} not installed (apt-get install -y chromium)"),
]
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is missing")


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Demo]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    d = start_demo("40hz", port=port, viser=False, models_dir=MODELS,
                   data_dir=tmp_path_factory.mktemp("demo"))
    deadline = time.monotonic() + 15
    while not (d.agent.gs and d.agent.gs.connected) and time.monotonic() < deadline:
        time.sleep(0.1)
    yield d
    d.close()


def wait_js(page: Any, expression: str, timeout_s: float) -> None:
    """Poll a JS expression until truthy (Playwright's wait_for_function uses eval, which
    the dashboard's CSP forbids)."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(expression):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for: {expression}")
        time.sleep(0.05)


def test_operator_flies_the_real_agent_from_the_browser(demo: Demo) -> None:
    problems: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1500, "height": 1300})
        page.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
        page.goto(demo.url)
        wait_js(page, "document.body.dataset.ready === '1'", 15.0)
        for canvas in ("#hm-down_x", "#hm-down_y", "#hm-front"):
            wait_js(page, f"Number(document.querySelector('{canvas}').dataset.frames) > 5", 15.0)
        sync_api.expect(page.locator("#st-profile")).to_have_text("40hz", timeout=10_000)
        # the agent's avoidance (decision + the setpoint last sent) reaches the Vehicle panel
        # and the map (the real agent used to send none: only the synthetic vehicle did)
        sync_api.expect(page.locator("#st-avoidance")).to_contain_text("(vx ", timeout=10_000)
        wait_js(page, "document.querySelector('#map').dataset.points !== undefined", 10.0)
        # profile switch, answered by the agent's real radar restart
        page.locator("#profile-buttons button[data-profile='50hz']").click()
        # the detail (and its switch button) is re-rendered once the 50hz profile has loaded
        sync_api.expect(page.locator("#profile-detail")).to_have_attribute("data-profile", "50hz")
        page.locator("#profile-switch").click()
        sync_api.expect(page.locator("#profile-result")).to_contain_text("switched to 50hz",
                                                                          timeout=15_000)
        assert demo.agent.profile.name == "50hz"
        sync_api.expect(page.locator("#st-profile")).to_have_text("50hz", timeout=10_000)
        # mission: the editor's default mission, uploaded, started, aborted from the header
        page.locator("#mission-upload").click()
        sync_api.expect(page.locator("#mission-result")).to_contain_text("uploaded",
                                                                          timeout=15_000)
        page.locator("#mission-start").click()
        sync_api.expect(page.locator("#mission-state")).to_have_attribute(
            "data-state", "running", timeout=15_000)
        ex = demo.agent.missions.executor
        assert ex is not None and ex.state == "running"
        time.sleep(2.0)
        page.locator("#abort-btn").click()  # it asks first
        page.locator("#confirm-yes").click()
        sync_api.expect(page.locator("#mission-result")).to_contain_text("abort",
                                                                          timeout=15_000)
        deadline = time.monotonic() + 15
        while demo.agent.missions.executor.state in ("running", "paused") and \
                time.monotonic() < deadline:
            time.sleep(0.1)
        assert demo.agent.missions.executor.state != "running"
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "dashboard_real_agent.png"), full_page=True)
        browser.close()
    assert problems == []
