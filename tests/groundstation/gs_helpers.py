"""Helpers for the ground-station tests: known tokens, enrolled test vehicles with known keys,
settings, a real uvicorn on 127.0.0.1, a browser tab that never reads and a relay of heatmaps
to a reading one (a unique module name, so other test folders' conftest files never shadow
it)."""

from __future__ import annotations

import base64
import os
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import uvicorn
from fastapi import FastAPI

from groundstation.enrolment import VehicleKeys
from groundstation.settings import Settings, load_settings
from onboard_agent.heatmap_frame import Heatmap, HeatmapKind
from onboard_agent.runtime.gslink import GroundStationLink

OPERATOR, VIEWER = ("operator-token-0123456789", "viewer-token-0123456789")
TEST_VEHICLES = ("sim1", "sim2", "v1", "v2", "v3", "v4", "fast", "v")
"""Enrolled by :func:`make_settings`, each with the key :func:`agent_key` gives."""


def agent_key(vehicle_id: str = "sim1") -> str:
    """The key a test vehicle is enrolled with (fixed, so tests can say hello without I/O)."""
    return f"test-key-{vehicle_id}-".ljust(40, "0")


AGENT = agent_key("sim1")
OP_HEADERS = {"Authorization": f"Bearer {OPERATOR}"}
VIEW_HEADERS = {"Authorization": f"Bearer {VIEWER}"}


def make_settings(data_dir: Path, **kw: object) -> Settings:
    base: dict[str, object] = dict(
        data_dir=data_dir,
        operator_token=OPERATOR,
        viewer_token=VIEWER,
        viser=False,
        command_timeout_s=3.0,
    )
    base.update(kw)
    keys = VehicleKeys.in_dir(data_dir)
    for vid in TEST_VEHICLES:
        keys.enrol(vid, agent_key(vid))
    return load_settings(None, **base)


@dataclass
class LiveStation:
    app: FastAPI
    server: uvicorn.Server
    port: int

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def agent_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/api/agent"

    @property
    def station(self):  # type: ignore[no-untyped-def]
        return self.app.state.station


def serve(app: FastAPI, port: int = 0, log_level: str = "warning") -> Iterator[LiveStation]:
    """Run ``app`` in a real uvicorn on 127.0.0.1 (``port`` 0: a free one) until closed."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level=log_level, ws_max_size=1 << 20))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        if time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.01)
    try:
        yield LiveStation(app, server, port)
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


def frozen_stream(port: int, vehicle: str, token: str) -> tuple[socket.socket, bool]:
    """A raw WebSocket client (a browser tab) that completes the stream handshake if the
    station admits it and then never reads; (socket, admitted)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        f"GET /api/vehicles/{vehicle}/stream HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
        f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
        f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: bearer, {token}\r\n\r\n".encode()
    )
    return sock, b" 101 " in sock.recv(1024).split(b"\r\n", 1)[0]


def relay_heatmaps(link: GroundStationLink, browser: Any, n: int, gap_s: float,
                   timeout_s: float, seed: int) -> list[int]:
    """Send ``n`` 32 kB front heatmaps from the agent link, ``gap_s`` apart, and return the
    frame indices the reading ``browser`` (a websockets client) received, in order."""
    px = np.random.default_rng(seed).integers(0, 256, (128, 256), dtype=np.uint8)
    got: list[int] = []

    def read() -> None:
        deadline = time.monotonic() + timeout_s
        while len(got) < n and time.monotonic() < deadline:
            msg = browser.recv(timeout=timeout_s)
            if isinstance(msg, bytes):
                got.append(int.from_bytes(msg[4:8], "little"))

    reader = threading.Thread(target=read)
    reader.start()
    for k in range(n):
        link.send(Heatmap(HeatmapKind.FRONT, k, 1.0 + k, px))
        time.sleep(gap_s)
    reader.join(timeout_s + 5)
    return got


def authorize_as_operator(schema: Any) -> None:
    """Make every case of a schemathesis ``schema`` carry the operator's bearer token."""

    @schema.auth()
    class _OperatorAuth:
        def get(self, case, ctx):  # type: ignore[no-untyped-def]
            return OPERATOR

        def set(self, case, data, ctx):  # type: ignore[no-untyped-def]
            case.headers = {**(case.headers or {}), "Authorization": f"Bearer {data}"}
