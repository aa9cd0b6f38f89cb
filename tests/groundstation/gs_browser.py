"""Helpers for the Chromium (Playwright) dashboard tests: Debian's chromium, its flags, a
CSP-safe wait and a dashboard tab that records every console message, page error and failed
response (a unique module name, so other test folders' conftest files never shadow it)."""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from gs_helpers import LiveStation

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
    "--disable-quic",
]


CHROMIUM_MARKS = [
    pytest.mark.browser,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None,
                       reason=f"{CHROMIUM} not installed (apt-get install -y chromium)"),
]
"""``pytestmark`` of every Chromium test module."""


def launch_chromium() -> Iterator[Any]:
    """Debian's headless Chromium through Playwright (a module-scoped fixture's body)."""
    from playwright import sync_api

    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


def wait_js(pg: Any, expression: str, timeout: float = 10_000) -> None:
    """Poll a JS expression until it is truthy (``timeout`` ms). Playwright's own
    wait_for_function evaluates strings with eval, which the dashboard's CSP forbids."""
    deadline = time.monotonic() + timeout / 1000
    while not _evaluate(pg, expression):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} ms waiting for: {expression}")
        time.sleep(0.05)


def _evaluate(pg: Any, expression: str) -> Any:
    """``pg.evaluate``, falsy while the page is between two documents (a reload)."""
    try:
        return pg.evaluate(expression)
    except Exception as exc:
        if "context was destroyed" in str(exc) or "navigat" in str(exc):
            return False
        raise


class Page:
    """A dashboard tab that records page errors, console errors and failed responses
    (``console``: every console message of any level, for tests that want it empty)."""

    def __init__(self, browser: Any, live: LiveStation, token: str,
                 viewport: tuple[int, int] = (1500, 1300)) -> None:
        self.problems: list[str] = []
        self.console: list[str] = []
        self.page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
        self.page.on("pageerror", lambda e: self.problems.append(f"pageerror: {e}"))
        self.page.on("console", self._console)
        self.page.on(
            "response", lambda r: r.status >= 400 and self.problems.append(f"{r.status} {r.url}")
        )
        self.page.goto(f"{live.http}/#token={token}")
        wait_js(self.page, "document.body.dataset.ready === '1'", timeout=15_000)

    def _console(self, m: Any) -> None:
        self.console.append(f"{m.type}: {m.text}")
        if m.type == "error":
            self.problems.append(m.text)

    def frames(self, selector: str) -> int:
        return int(self.page.eval_on_selector(selector, "e => Number(e.dataset.frames || 0)"))

    def close(self) -> None:
        self.page.close()
