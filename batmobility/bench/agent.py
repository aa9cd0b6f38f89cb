"""``batmobility bench agent``: the onboard agent at full rate with everything attached.

Set-up (each part in its own process, as on the real system):

- raw frames of both radars are first recorded into capture folders from simulator scenes
  (a sweep over carpet, a corridor ahead), then replayed in a loop at their real frame rate
  through the DCA1000 and TI-CLI emulators, next to the simulated PX4 (MAVLink over UDP);
- a real ground station (uvicorn) with ``browsers`` WebSocket dashboard clients reading all
  telemetry;
- this process runs the agent exactly as ``batmobility agent`` does.

Reported: downward updates, late (latency above one frame period) and lost frames,
end-to-end latency from frame complete to MAVLink sent (p50 / p99 / max), CPU per core
(from /proc/stat) and this process's resident memory at the start and end of the measured
window (the soak figure). As a reference, the same recorded frames then run through the
plain reference DSP (:mod:`onboard_agent.dsp.reference`) and the same model in this
process, and the ratio of the per-update processing times is printed.
"""

from __future__ import annotations

import multiprocessing as mp
import resource
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard_agent.radar.capture import CaptureReader
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.recording import record
from onboard_agent.runtime.agent import Agent
from onboard_agent.runtime.config import AgentConfig, GroundStationConfig, SourcesConfig
from onboard_agent.sim.radar.source import open_source


@dataclass
class AgentBench:
    profile: str
    seconds: float
    browsers: int
    updates: int = 0
    late: int = 0
    lost_frames: int = 0
    gappy: int = 0
    latency_ms: list[float] = field(default_factory=list)
    cpu_per_core: list[float] = field(default_factory=list)
    steal_per_core: list[float] = field(default_factory=list)  # % taken by the hypervisor
    rss_start_mb: float = 0.0
    rss_end_mb: float = 0.0
    fast_ms: list[float] = field(default_factory=list)
    reference_ms: list[float] = field(default_factory=list)
    telemetry_dropped: int = 0
    late_reports: list[str] = field(default_factory=list)  # the agent's "late update" events
    stage_ms: dict[str, tuple[float, ...]] = field(default_factory=dict)  # p50, p99 per stage
    browsers_received: int = 0


def _cpu_times() -> list[tuple[int, int, int]]:
    """(busy, total, steal) jiffies per core from /proc/stat; steal (time the hypervisor
    gave to other guests) is not counted as busy."""
    out = []
    with open("/proc/stat") as fh:
        for line in fh:
            if line.startswith("cpu") and line[3].isdigit():
                v = [int(x) for x in line.split()[1:]]
                idle, steal = v[3] + v[4], v[7] if len(v) > 7 else 0
                out.append((sum(v) - idle - steal, sum(v), steal))
    return out


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def record_frames(profile: str, seconds: float, out: Path) -> dict[str, Path]:
    """Record ``seconds`` of simulated raw frames of both radars into capture folders."""
    scenes = {"down": "carpet?motion=sweep&seed=3", "front": "corridor?seed=3"}
    paths = {}
    for role, scene in scenes.items():
        src = open_source(f"sim://{scene}&profile={profile}&role={role}")
        path = out / role
        record(src, path, duration_s=seconds, notes="bench agent")
        paths[role] = path
    return paths


def run_agent_bench(profile: str = "50hz", seconds: float = 60.0, browsers: int = 10,
                    record_s: float = 2.0, models_dir: Path | None = None) -> AgentBench:
    from batmobility.bench.station import bench_key, browser_clients, serve_station
    from batmobility.demo import SimWorld

    res = AgentBench(profile, seconds, browsers)
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        captures = record_frames(profile, record_s, Path(tmp) / "captures")
        world = SimWorld(profile, replay=captures)
        ports: mp.Queue[int] = ctx.Queue()
        station = ctx.Process(target=serve_station, args=(str(Path(tmp) / "gs"), ports, ["bench"]),
                              daemon=True)
        station.start()
        port = ports.get(timeout=60)
        cfg = AgentConfig(
            vehicle_id="bench", profile=profile, models_dir=models_dir, preload_profiles=[],
            sources=SourcesConfig(down=world.urls["down"], front=world.urls["front"]),
            mavlink={"connection": f"udpout:127.0.0.1:{world.vehicle_port}"},  # type: ignore[arg-type]
            groundstation=GroundStationConfig(url=f"ws://127.0.0.1:{port}/api/agent",
                                              token=bench_key("bench")),
            recording={"dir": Path(tmp) / "rec"},  # type: ignore[arg-type]
        )
        agent = Agent(cfg).start()
        pool = None
        out: mp.Queue[Any] = ctx.Queue()
        try:
            deadline = time.monotonic() + 30
            while not (agent.gs and agent.gs.connected) and time.monotonic() < deadline:
                time.sleep(0.1)
            url = f"ws://127.0.0.1:{port}/api/vehicles/bench/stream"
            pool = ctx.Process(target=browser_clients, args=(url, browsers, seconds + 8, out),
                               daemon=True)
            pool.start()
            time.sleep(5.0)  # warm-up: FIFO full, browsers connected, caches hot
            c0 = dict(agent.counters.values)
            cpu0, res.rss_start_mb = _cpu_times(), _rss_mb()
            time.sleep(seconds)
            cpu1, res.rss_end_mb = _cpu_times(), _rss_mb()
            c1 = dict(agent.counters.values)
            res.updates = c1["down_updates"] - c0["down_updates"]
            res.latency_ms = list(agent.latencies_ms)[-res.updates:]
            res.stage_ms = agent.stage_times.percentiles(res.updates)
            res.late = c1["down_late"] - c0["down_late"]
            res.gappy = c1["down_gappy"] - c0["down_gappy"]
            expected = int(seconds * load_profile(profile).update_rate_hz)
            res.lost_frames = max(0, expected - 1 - (c1["down_frames"] - c0["down_frames"]))
            pairs = list(zip(cpu0, cpu1, strict=True))
            res.cpu_per_core = [100.0 * (a[0] - b[0]) / max(a[1] - b[1], 1) for b, a in pairs]
            res.steal_per_core = [100.0 * (a[2] - b[2]) / max(a[1] - b[1], 1) for b, a in pairs]
            res.telemetry_dropped = agent.gs.stats()["dropped"] if agent.gs else 0
            res.late_reports = [e.text for e in agent.events if e.text.startswith("late update")]
        finally:
            agent.stop()
            if pool is not None:
                res.browsers_received = out.get(timeout=30)[0]
                pool.join(10)
            world.close()
            station.terminate()
            station.join(10)
        res.fast_ms, res.reference_ms = _reference_ratio(profile, captures["down"], agent)
    return res


def _reference_ratio(profile: str, capture: Path, agent: Agent) -> tuple[list[float],
                                                                         list[float]]:
    """Per-update processing time of the agent's pipeline vs the plain reference DSP with
    the same model, on the same recorded frames, in this process."""
    from onboard_agent.dsp.reference import ReferenceFlow

    prof = load_profile(profile)
    reader = CaptureReader(capture)
    asm = CubeAssembler(reader.radar)
    frames = [asm.frame(r) for r in reader.raw_frames()]
    pipe = agent.down_pipe
    ref = ReferenceFlow(prof)
    fast, slow = [], []
    for _ in range(3):
        for f in frames:
            t0 = time.perf_counter()
            pipe.process(f)
            fast.append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            h = ref.update(f.cube)
            if h.heatmap is not None:
                pipe.model.predict(h.heatmap)
            slow.append((time.perf_counter() - t0) * 1e3)
    return fast, slow


def report(r: AgentBench) -> str:
    lat = np.asarray(r.latency_ms)
    fast, slow = np.median(r.fast_ms), np.median(r.reference_ms)
    lines = [
        f"agent bench: profile {r.profile}, {r.seconds:g} s measured, {r.browsers} dashboard "
        "clients, replayed frames of both radars through the DCA1000 emulators",
        f"downward updates   {r.updates} ({r.updates / r.seconds:.1f} /s), late {r.late}, "
        f"lost frames {r.lost_frames}, gappy {r.gappy}",
        f"latency (frame complete -> MAVLink sent)  p50 {np.percentile(lat, 50):.2f} ms  "
        f"p99 {np.percentile(lat, 99):.2f} ms  max {lat.max():.2f} ms",
        "stages p50 / p99 (ms)  " + ", ".join(f"{k} {v[0]:.2f} / {v[1]:.2f}"
                                             for k, v in r.stage_ms.items()),
        f"pipeline vs plain reference (same frames, same model)  p50 {fast:.2f} ms vs "
        f"{slow:.2f} ms  (x{slow / fast:.1f})",
        "CPU per core       " + "  ".join(f"{c:.0f} %" for c in r.cpu_per_core)
        + "  (whole machine: agent, simulated hardware, station, browsers); stolen by the "
        "hypervisor " + "  ".join(f"{c:.1f} %" for c in r.steal_per_core),
        f"agent memory (RSS) {r.rss_start_mb:.1f} MB -> {r.rss_end_mb:.1f} MB "
        f"({r.rss_end_mb - r.rss_start_mb:+.1f} MB over the run)",
        f"telemetry dropped on the agent link {r.telemetry_dropped}; browsers received "
        f"{r.browsers_received} messages",
    ]
    lines += [f"  {text}" for text in r.late_reports]
    return "\n".join(lines)
