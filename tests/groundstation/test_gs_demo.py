"""`batmobility demo --mission none` as a process (simulated PX4 and radars, the real agent
with the shipped models, the station), flown from the dashboard in Debian's headless
Chromium: a mission uploaded while the demo runs is accepted, runs, pauses, resumes and
finishes, and the progress bar says so at every stage; the demo stays up afterwards and
stops cleanly on SIGINT.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from gs_browser import ARGS, ARTIFACTS, CHROMIUM, CHROMIUM_MARKS, wait_js

pytestmark = CHROMIUM_MARKS
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is missing")
expect = sync_api.expect
BATMOBILITY = Path(sys.executable).with_name("batmobility")


@pytest.fixture
def demo(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.Popen(
        [str(BATMOBILITY), "demo", "--mission", "none", "--headless", "--no-viser",
         "--port", str(port), "--models", str(root / "models")],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    url = None
    deadline = time.monotonic() + 120
    lines = []
    while url is None and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        lines.append(line)
        m = re.match(r"dashboard: (\S+)", line)
        url = m.group(1) if m else None
    assert url is not None, "".join(lines)
    try:
        yield proc, url
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def test_a_mission_from_the_dashboard_flies_in_the_idle_demo(demo) -> None:  # type: ignore[no-untyped-def]
    proc, url = demo
    problems: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1440, "height": 1000})
        page.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
        page.on("console", lambda m: m.type == "error" and problems.append(m.text))
        page.goto(url)
        wait_js(page, "document.body.dataset.ready === '1'", timeout=30_000)
        expect(page.locator("#link-badge")).to_have_text("bat1 connected", timeout=30_000)
        state = page.locator("#mission-state")
        # like an operator: wait for PX4's heartbeat before flying (a loaded machine starts
        # the simulated PX4 late)
        try:
            wait_js(page, "parseFloat(document.querySelector('#st-px4').textContent) < 1",
                    timeout=120_000)
        except AssertionError:
            raise AssertionError(page.locator("#status-list").inner_text()) from None
        # nothing flies until the operator says so
        assert state.get_attribute("data-state") == "idle"
        page.locator("#mission-upload").click()  # the editor's default 5-step draft
        expect(page.locator("#mission-result")).to_have_text("uploaded dashboard (5 steps)",
                                                             timeout=30_000)
        page.locator("#mission-start").click()
        expect(state).to_have_attribute("data-state", "running", timeout=30_000)
        # pause in the hover step (take-off done), hold, resume
        wait_js(page, "/step 2\\/5|failed/.test(document.querySelector('#mission-state')"
                ".textContent)", timeout=90_000)
        assert state.get_attribute("data-state") == "running", page.locator(
            "#event-log").inner_text()  # a failed take-off names its reason there
        page.locator("#mission-pause").click()
        expect(state).to_have_attribute("data-state", "paused", timeout=30_000)
        expect(page.locator("#mission-bar")).to_have_attribute("value", "1")
        page.locator("#mission-resume").click()
        expect(state).to_have_attribute("data-state", "running", timeout=30_000)
        expect(state).to_have_attribute("data-state", "done", timeout=180_000)
        expect(state).to_have_text("done — dashboard, all 5 steps")
        bar = page.locator("#mission-bar")
        assert bar.get_attribute("value") == bar.get_attribute("max") == "5"
        expect(page.locator("#st-armed")).to_have_text("disarmed", timeout=30_000)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "demo-mission-none.png"), full_page=True)
        browser.close()
    assert problems == []
    assert proc.poll() is None  # the idle demo outlives the mission
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert "=== demo summary ===" in out and "mission           finished" in out
