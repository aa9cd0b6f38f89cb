"""Helpers for the ground-station tests: known tokens, enrolled test vehicles with known keys,
settings, and a real uvicorn on 127.0.0.1 (a unique module name, so other test folders'
conftest files never shadow it)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import uvicorn
from fastapi import FastAPI

from groundstation.enrolment import VehicleKeys
from groundstation.settings import Settings, load_settings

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
