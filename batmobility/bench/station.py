"""``batmobility bench groundstation``: does fan-out to many browsers slow the agent?

A real station (uvicorn on 127.0.0.1, free port, 3D view off) and a real
:class:`~onboard_agent.runtime.gslink.GroundStationLink` streaming a full telemetry set at
``rate_hz`` (flow + timings + two 24 x 24 doppler-angle heatmaps every update, obstacles and
a 60 x 91 range-angle heatmap every 4th). Two phases with the same load: no browser (the
reference), then ``browsers`` WebSocket clients reading everything. Reported per phase:
the agent-side cost of ``send()`` (what the flight loop pays) and the end-to-end latency from
``send()`` to a browser receiving the flow message, as median and p99, plus the ratio of the
loaded phase to the reference, and frames dropped anywhere.
"""

from __future__ import annotations

import asyncio
import json
import math
import multiprocessing as mp
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import uvicorn
from pydantic import BaseModel

from groundstation.app import create_app
from groundstation.enrolment import VehicleKeys
from groundstation.settings import load_settings
from onboard_agent.heatmap_frame import Heatmap, HeatmapKind, quantize
from onboard_agent.protocol import Ack, Flow, Obstacles, Timings
from onboard_agent.runtime.gslink import GroundStationLink


@dataclass
class Phase:
    browsers: int
    send_us: list[float] = field(default_factory=list)
    e2e_ms: list[float] = field(default_factory=list)
    received: int = 0
    link_dropped: int = 0
    hub_dropped: int = 0


TOKENS = {"operator_token": "bench-operator-000000", "viewer_token": "bench-viewer-0000000"}


def bench_key(vehicle_id: str) -> str:
    """The key a benchmark vehicle is enrolled with (a throw-away station, fixed keys)."""
    return f"bench-key-{vehicle_id}-".ljust(40, "0")


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def serve_station(data_dir: str, ports: mp.Queue, vehicles: list[str]) -> None:
    """Station process: uvicorn on a free 127.0.0.1 port, reported through ``ports``, with
    ``vehicles`` enrolled (keys from :func:`bench_key`)."""
    keys = VehicleKeys.in_dir(Path(data_dir))
    for vid in vehicles:
        keys.enrol(vid, bench_key(vid))
    settings = load_settings(None, data_dir=Path(data_dir), viser=False, **TOKENS)
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    ports.put(sock.getsockname()[1])
    server = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning"))
    server.run(sockets=[sock])


def browser_clients(url: str, n: int, seconds: float, out: mp.Queue) -> None:
    """Browser process: ``n`` clients read everything for ``seconds``; reports
    (received frames, flow latencies in ms)."""
    from websockets.asyncio.client import connect

    e2e: list[float] = []
    received = 0

    async def one(stop: float) -> None:
        nonlocal received
        protocols = ["bearer", TOKENS["viewer_token"]]
        async with connect(url, subprotocols=protocols, max_size=None) as ws:  # type: ignore[arg-type]
            while time.monotonic() < stop:
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                received += 1
                if isinstance(msg, str) and msg.startswith('{"type":"flow"'):
                    e2e.append((time.time() - json.loads(msg)["t"]) * 1e3)

    async def main() -> None:
        stop = time.monotonic() + seconds
        await asyncio.gather(*(one(stop) for _ in range(n)))

    asyncio.run(main())
    out.put((received, e2e))


def _stream(link: GroundStationLink, phase: Phase, rate_hz: float, seconds: float) -> None:
    rng = np.random.default_rng(0)
    down = quantize(rng.random((24, 24)), 0, 1)
    front = quantize(rng.random((60, 91)), 0, 1)
    period = 1.0 / rate_hz
    next_t = time.perf_counter()
    for k in range(int(seconds * rate_hz)):
        t = time.time()
        items: list[BaseModel | Heatmap] = [
            Flow(
                t=t, frame=k, vx=0.3, vy=-0.1, flow_x=0.2, flow_y=-0.07, altitude=1.5, quality=255
            ),
            Timings(t=t, pipeline="down", frame=k, stages_ms={"dsp": 1.0, "total": 2.0}),
            Heatmap(HeatmapKind.DOWN_X, k, t, down),
            Heatmap(HeatmapKind.DOWN_Y, k, t, down),
        ]
        if k % 4 == 0:
            items += [
                Obstacles(t=t, frame=k, p_left=0.1, p_center=0.2, p_right=0.3),
                Heatmap(HeatmapKind.FRONT, k, t, front),
            ]
        for item in items:
            t0 = time.perf_counter()
            link.send(item)
            phase.send_us.append((time.perf_counter() - t0) * 1e6)
        next_t += period
        time.sleep(max(0.0, next_t - time.perf_counter()))


def run_bench(browsers: int, seconds: float, rate_hz: float) -> list[Phase]:
    """Phases with 0 browsers (reference for send()), 1 browser (reference for end-to-end
    latency) and ``browsers`` browsers, in that order. The station and the browsers run in
    their own processes, as they would on other machines; this process is the agent."""
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        ports: mp.Queue = ctx.Queue()
        vehicles = [f"bench{n}" for n in (0, 1, browsers)]
        station = ctx.Process(target=serve_station, args=(tmp, ports, vehicles), daemon=True)
        station.start()
        try:
            port = ports.get(timeout=30)
            return [_phase(ctx, port, n, seconds, rate_hz) for n in (0, 1, browsers)]
        finally:
            station.terminate()
            station.join(10)


def _phase(ctx: Any, port: int, n: int, seconds: float, rate_hz: float) -> Phase:
    phase = Phase(browsers=n)
    vid = f"bench{n}"
    url = f"ws://127.0.0.1:{port}/api/agent"
    link = GroundStationLink(
        url, vid, bench_key(vid), lambda c: Ack.success(c), queue_size=1024
    )
    link.start()
    deadline = time.monotonic() + 30
    while not link.wait_connected(0.5):  # the station process may still be starting
        if time.monotonic() > deadline:
            raise RuntimeError(f"bench agent could not connect: {link.last_error}")
    out: mp.Queue = ctx.Queue()
    stream_url = f"ws://127.0.0.1:{port}/api/vehicles/{vid}/stream"
    pool = ctx.Process(target=browser_clients, args=(stream_url, n, seconds + 3.0, out),
                       daemon=True)
    if n:
        pool.start()
        time.sleep(2.0)  # let the browser process start and connect
    _stream(link, phase, rate_hz, seconds)
    if n:
        phase.received, phase.e2e_ms = out.get(timeout=30)
        pool.join(10)
    phase.link_dropped = link.stats()["dropped"]
    link.stop()
    summary = httpx.get(
        f"http://127.0.0.1:{port}/api/vehicles/{vid}",
        headers={"Authorization": f"Bearer {TOKENS['viewer_token']}"},
    ).json()
    phase.hub_dropped = int(summary["browser_dropped"])
    return phase


def report(phases: list[Phase]) -> str:
    """A table of the phases and the ratios of the loaded phase to the references."""
    none, one, loaded = phases
    rows = [
        f"{'phase':24s} {'send() median us':>17s} {'send() p99 us':>14s} "
        f"{'e2e median ms':>14s} {'e2e p99 ms':>11s} {'received':>9s} {'dropped':>8s}"
    ]
    for ph in phases:
        label = f"{ph.browsers} browser(s)" if ph.browsers else "no browser"
        rows.append(
            f"{label:24s} {_pct(ph.send_us, 50):17.2f} {_pct(ph.send_us, 99):14.2f} "
            f"{_pct(ph.e2e_ms, 50):14.2f} {_pct(ph.e2e_ms, 99):11.2f} {ph.received:9d} "
            f"{ph.link_dropped + ph.hub_dropped:8d}"
        )
    n = loaded.browsers
    rows.append(
        f"ratio {n} browsers / no browser, agent send(): median "
        f"{_pct(loaded.send_us, 50) / _pct(none.send_us, 50):.2f}, p99 "
        f"{_pct(loaded.send_us, 99) / _pct(none.send_us, 99):.2f}"
    )
    rows.append(
        f"ratio {n} browsers / 1 browser, end-to-end: median "
        f"{_pct(loaded.e2e_ms, 50) / _pct(one.e2e_ms, 50):.2f}, p99 "
        f"{_pct(loaded.e2e_ms, 99) / _pct(one.e2e_ms, 99):.2f}"
    )
    return "\n".join(rows)
