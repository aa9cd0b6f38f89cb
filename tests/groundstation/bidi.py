"""A small WebDriver BiDi client for the Firefox dashboard tests.

Playwright drives only its own patched Firefox builds, which cannot be downloaded here;
Debian's ``firefox-esr`` speaks the W3C WebDriver BiDi protocol itself when started with
``--remote-debugging-port``. This client starts it headless on 127.0.0.1 with a throw-away
profile, opens a session and offers the few commands the tests need (navigate, evaluate a
script, collect console errors and uncaught exceptions).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import re
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from websockets.sync.client import ClientConnection, connect

FIREFOX = shutil.which("firefox-esr") or shutil.which("firefox")


class BidiError(RuntimeError):
    """A BiDi command answered with an error, or the browser did not come up."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Firefox:
    """Headless Firefox under WebDriver BiDi; use as a context manager."""

    def __init__(self, width: int = 1500, height: int = 1300) -> None:
        if FIREFOX is None:
            raise BidiError("firefox-esr is not installed")
        self.port = _free_port()
        self._profile = tempfile.TemporaryDirectory(prefix="bm-firefox-")
        Path(self._profile.name, "user.js").write_text(
            'user_pref("browser.shell.checkDefaultBrowser", false);\n'
            'user_pref("datareporting.policy.dataSubmissionEnabled", false);\n'
            'user_pref("toolkit.telemetry.reportingpolicy.firstRun", false);\n'
            'user_pref("app.update.auto", false);\n'
            'user_pref("network.captive-portal-service.enabled", false);\n'
            'user_pref("network.connectivity-service.enabled", false);\n'
        )
        self._proc = subprocess.Popen(
            [
                FIREFOX, "--headless", "--no-remote", "--profile", self._profile.name,
                f"--remote-debugging-port={self.port}", f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self._ids = itertools.count(1)
        self.errors: list[str] = []
        self.ws = self._connect()
        self.version = self.command("session.new", {"capabilities": {}})["capabilities"][
            "browserVersion"
        ]
        self.command("session.subscribe", {"events": ["log.entryAdded"]})
        self.context = self.command("browsingContext.getTree", {})["contexts"][0]["context"]

    def _connect(self) -> ClientConnection:
        assert self._proc.stderr is not None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # Firefox prints the address when it listens
            line = self._proc.stderr.readline()
            if not line and self._proc.poll() is not None:
                raise BidiError(f"firefox exited with {self._proc.returncode}")
            found = re.search(r"WebDriver BiDi listening on (ws://\S+)", line)
            if found:
                return connect(f"{found.group(1)}/session", max_size=None, open_timeout=10)
        raise BidiError("firefox did not start its WebDriver BiDi server within 60 s")

    def command(self, method: str, params: dict[str, Any], timeout: float = 30.0) -> Any:
        """Send one command and return its result (events that arrive meanwhile are kept)."""
        cid = next(self._ids)
        self.ws.send(json.dumps({"id": cid, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BidiError(f"{method}: no answer within {timeout} s")
            msg = json.loads(self.ws.recv(timeout=left))
            if msg.get("type") == "event":
                self._event(msg)
            elif msg.get("id") == cid:
                if msg.get("type") == "error":
                    raise BidiError(f"{method}: {msg.get('error')}: {msg.get('message')}")
                return msg["result"]

    def _event(self, msg: dict[str, Any]) -> None:
        if msg.get("method") == "log.entryAdded":
            entry = msg["params"]
            if entry.get("level") == "error":
                self.errors.append(f"{entry.get('type')}: {entry.get('text')}")

    def navigate(self, url: str) -> None:
        self.command(
            "browsingContext.navigate", {"context": self.context, "url": url, "wait": "complete"}
        )

    def evaluate(self, expression: str) -> Any:
        """Value of a JavaScript expression in the page (promises awaited); JSON-like types."""
        result = self.command(
            "script.evaluate",
            {
                "expression": expression,
                "target": {"context": self.context},
                "awaitPromise": True,
                "resultOwnership": "none",
            },
        )
        if result.get("type") == "exception":
            details = result["exceptionDetails"]
            raise BidiError(f"script threw: {details.get('text')}")
        return _value(result["result"])

    def wait_for(self, expression: str, timeout: float = 10.0) -> Any:
        """Poll ``expression`` until it is truthy; returns its value."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise BidiError(f"timed out after {timeout} s waiting for: {expression}")
            time.sleep(0.1)

    def set_viewport(self, width: int, height: int) -> None:
        """Resize the page's viewport (CSS px)."""
        self.command("browsingContext.setViewport", {
            "context": self.context, "viewport": {"width": width, "height": height}})

    def pointer_move(self, x: float, y: float) -> None:
        """Move the mouse to viewport point (x, y), as a person would (real input events)."""
        self.command("input.performActions", {"context": self.context, "actions": [{
            "type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"},
            "actions": [{"type": "pointerMove", "x": round(x), "y": round(y), "duration": 50}],
        }]})

    def url(self) -> str:
        return str(self.evaluate("location.href"))

    def close(self) -> None:
        with contextlib.suppress(Exception):  # the browser may already be gone
            self.command("browser.close", {}, timeout=10)
        try:
            self.ws.close()
        finally:
            try:
                self._proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._profile.cleanup()

    def __enter__(self) -> Firefox:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _value(remote: dict[str, Any]) -> Any:
    """A BiDi RemoteValue as a Python value (primitives, arrays and plain objects)."""
    kind, value = remote.get("type"), remote.get("value")
    if kind in ("undefined", "null"):
        return None
    if kind == "number" and isinstance(value, str):  # NaN, Infinity, -0
        return float(value)
    if kind == "array":
        return [_value(v) for v in value or []]
    if kind == "object":
        return {k if isinstance(k, str) else _value(k): _value(v) for k, v in value or []}
    return value
