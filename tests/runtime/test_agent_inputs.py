"""The agent with radar input users bring: unhealthy streams are refused (quality 0 to PX4, a
counter and an event); a profile made from a user's cfg runs with the model serving it."""

from __future__ import annotations

import socket
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from onboard_agent.paths import MODELS
from onboard_agent.radar.cfg import parse_cfg, radar_config_from_cfg
from onboard_agent.radar.fromcfg import profile_for_cfg
from onboard_agent.runtime.agent import Agent
from onboard_agent.runtime.config import AgentConfig, SourcesConfig
from onboard_agent.sim.radar.source import open_source


def received(sock: socket.socket) -> list[Any]:
    """OPTICAL_FLOW_RAD and DISTANCE_SENSOR messages waiting on PX4's port."""
    parser = mavutil.mavlink.MAVLink(None)
    out: list[Any] = []
    sock.setblocking(False)
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return out
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() in ("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR"):
                out.append(msg)


def agent_config(tmp_path: Path, vehicle_id: str, down: str, px4_port: int, **extra: Any
                 ) -> AgentConfig:
    """An agent with one downward source ``down`` whose MAVLink goes to ``px4_port``."""
    return AgentConfig(
        vehicle_id=vehicle_id, preload_profiles=[], sources=SourcesConfig(down=down),
        mavlink={"connection": f"udpout:127.0.0.1:{px4_port}"},  # type: ignore[arg-type]
        recording={"dir": tmp_path / "rec"},  # type: ignore[arg-type]
        **extra,
    )


def test_saturated_stream_gives_an_event_and_quality_zero(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as px4:  # PX4's MAVLink port
        px4.bind(("127.0.0.1", 0))
        px4.settimeout(5.0)
        port = px4.getsockname()[1]
        cfg = agent_config(tmp_path, "sat",
                           "sim://point?amplitude=32767&noise=2000&realtime=1", port,
                           profile="40hz")
        # no PX4 answers: flow is sent regardless
        agent = Agent(cfg, open_url=open_source).start(wait_px4_s=0.1)
        try:
            deadline = time.monotonic() + 20
            while agent.counters.values["down_unhealthy"] < 5 and time.monotonic() < deadline:
                time.sleep(0.05)
            values = dict(agent.counters.values)
            last = agent.last_down
            events = [e.text for e in agent.events if e.source == "down"]
            msgs = received(px4)
        finally:
            agent.stop()
    flows = [m for m in msgs if m.get_type() == "OPTICAL_FLOW_RAD"]
    ranges = [m for m in msgs if m.get_type() == "DISTANCE_SENSOR"]
    assert flows and all(m.quality == 0 for m in flows)
    assert ranges and all(m.signal_quality == 1 for m in ranges)  # 1 = invalid: no range
    assert values["down_unhealthy"] >= 5 and values["down_valid"] == 0
    assert last is not None and last.health == "saturation" and last.quality == 0
    sat = [t for t in events if t.startswith("saturation: down frame")]
    assert sat and "flow quality 0 to PX4" in sat[0]
    assert len(sat) <= 2  # rate-limited: at most one a second


@pytest.mark.parametrize("own_models", [False, True])
def test_a_profile_from_the_lab_cfg_flies(tmp_path: Path, own_models: bool) -> None:
    """`profiles from-cfg` output as the agent's profile: the sim radar runs the lab cfg's
    chirps, the 30hz model serves them, flow reaches PX4 with quality > 0 -- also from a
    ``models_dir`` of the user's (the agent looked there for flow_lab.onnx, not the serving
    flow_30hz.onnx)."""
    import tomli_w

    models_dir = None
    if own_models:
        models_dir = tmp_path / "models"
        models_dir.mkdir()
        for name in ("flow_30hz.onnx", "collision.onnx"):
            (models_dir / name).symlink_to(MODELS / name)

    lab_cfg = Path(__file__).parents[1] / "radar" / "data" / "6843ods_doppler_v0.cfg"
    prof = profile_for_cfg(radar_config_from_cfg(parse_cfg(lab_cfg.read_text())), "lab")
    toml = tmp_path / "lab.toml"
    toml.write_text(tomli_w.dumps(prof.to_toml_dict()))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as px4:
        px4.bind(("127.0.0.1", 0))
        cfg = agent_config(tmp_path, "lab", "sim://carpet?motion=steps&realtime=1",
                           px4.getsockname()[1], profile=str(toml), models_dir=models_dir)
        agent = Agent(cfg, open_url=open_source).start(wait_px4_s=0.1)
        try:
            deadline = time.monotonic() + 20
            while agent.counters.values["down_valid"] < 4 and time.monotonic() < deadline:
                time.sleep(0.05)
            msgs = received(px4)
            assert agent.down_pipe.profile.down.loops_per_frame == 20
        finally:
            agent.stop()
    assert agent.counters.values["down_valid"] >= 4
    assert any(m.get_type() == "OPTICAL_FLOW_RAD" and m.quality > 0 for m in msgs)


def test_a_radar_silence_does_not_end_the_downward_pipeline(tmp_path: Path) -> None:
    """The DCA1000's stream goes quiet for 1.5 s (5x the source's timeout) and comes back: the
    agent reports the silence once, as an error, keeps the downward thread and flies on the
    frames that follow (the thread used to die with 'no radar data', for the rest of the
    flight)."""
    from onboard_agent.sim.radar.catalog import point_scene
    from onboard_agent.sim.radar.dca1000_emulator import EmulatedRadar
    from onboard_agent.sim.radar.source import SimSource

    def frames_for(radar):  # type: ignore[no-untyped-def]
        frames = SimSource(point_scene(radar, "down", {"range_m": "1.1"}), radar,
                           "down").frame_bytes

        def frame(k: int) -> bytes:
            if k == 20:
                time.sleep(1.5)
            return frames(k)
        return frame

    with EmulatedRadar("xwr6843isk-ods", frames_for, speed=1.0) as rig, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as px4:
        px4.bind(("127.0.0.1", 0))
        cfg = agent_config(tmp_path, "quiet", rig.url("profile=40hz&role=down&timeout_s=0.3"),
                           px4.getsockname()[1], profile="40hz")
        agent = Agent(cfg, open_url=open_source).start(wait_px4_s=0.1)
        try:
            deadline = time.monotonic() + 30
            while agent.counters.values["down_frames"] < 40 and time.monotonic() < deadline:
                time.sleep(0.05)
            values = dict(agent.counters.values)
            events = [(e.level, e.text) for e in agent.events if e.source == "down"]
        finally:
            agent.stop()
    assert values["down_frames"] >= 40, events
    # the stream's own silence, once (a loaded machine may add one before the first packet)
    silent = [t for _, t in events if "no radar data for 0.3 s" in t and "(0 packets" not in t]
    assert len(silent) == 1 and "still listening" in silent[0], events
    assert ("error", silent[0]) in events
    assert values["down_silent"] == sum("no radar data" in t for _, t in events)
    assert any(t.startswith("radar data again after 1.") for _, t in events)
