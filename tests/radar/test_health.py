"""Input health: saturation, interference bursts and frozen data are refused (quality 0,
no altitude, an event), healthy frames -- leak, floor, movers -- pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard_agent.inference import flow_model
from onboard_agent.radar.capture import CaptureMeta, CaptureWriter
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.health import InputHealth
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import decode_frame, encode_frame
from onboard_agent.radar.source import ReplaySource
from onboard_agent.runtime.pipeline import DownwardPipeline
from onboard_agent.runtime.replay import replay_capture
from onboard_agent.sim.radar.catalog import point_scene
from onboard_agent.sim.radar.source import SimSource, open_source

PROFILE = load_profile("40hz")
RADAR = PROFILE.down


def raw_frames(n: int, **opts: str) -> list[bytes]:
    o = {"range_m": "1.3", "velocity_m_s": "0.4", "amplitude": "2000", "noise": "4", **opts}
    src = SimSource(point_scene(RADAR, "down", o), RADAR, "down", n)
    return [raw.data for raw in src.raw_frames()]


def with_burst(data: bytes, loop: int, amplitude: float) -> bytes:
    """Another FMCW radar's chirp crossing ours: a short fast-sweeping burst in one loop."""
    adc = decode_frame(data, RADAR).astype(np.complex128)
    n = np.arange(20, 36)
    burst = amplitude * np.hanning(n.size) * np.exp(1j * np.pi * 0.02 * (n - 20) ** 2)
    adc[loop, :, n] += burst[:, None]
    return encode_frame(adc, RADAR)


def checks(frames: list[bytes]) -> list[str]:
    asm, health = CubeAssembler(RADAR), InputHealth(RADAR, "down")
    return [health.check(asm.frame_bytes(d, i)).kind for i, d in enumerate(frames)]


def test_healthy_frames_pass() -> None:
    assert checks(raw_frames(6)) == [""] * 6
    # a strong static leak and a hovering radar: still live noise, nothing frozen
    assert checks(raw_frames(4, range_m="0.05", velocity_m_s="0", amplitude="20000")) == [""] * 4


def test_saturation_is_detected() -> None:
    frames = raw_frames(2, amplitude="32767", noise="2000")  # clipped at the 16-bit rails
    assert checks(frames) == ["saturation"] * 2


@pytest.mark.parametrize("amplitude, kind", [(10000.0, "interference"), (200.0, "")])
def test_interference_burst_is_detected(amplitude: float, kind: str) -> None:
    frames = raw_frames(3)
    frames[1] = with_burst(frames[1], 17, amplitude)
    assert checks(frames) == ["", kind, ""]


def test_frozen_data_is_detected() -> None:
    frames = raw_frames(3)
    frames[2] = frames[1]  # a stuck driver buffer hands the same frame again
    assert checks(frames) == ["", "", "frozen"]
    adc = decode_frame(frames[0], RADAR)
    adc[:] = adc[0]  # every loop the same chirp
    assert checks([encode_frame(adc, RADAR)]) == ["frozen"]
    # an all-zero frame is a lost frame, which the DSP reports, not frozen data
    assert checks([bytes(RADAR.bytes_per_frame)] * 2) == ["", ""]


def test_pipeline_sends_quality_zero_and_no_altitude() -> None:
    pipe = DownwardPipeline(PROFILE, flow_model(PROFILE))
    asm = CubeAssembler(RADAR)
    frames = raw_frames(6)
    frames[4] = with_burst(frames[4], 3, 20000.0)
    ups = [pipe.process(asm.frame_bytes(d, i)) for i, d in enumerate(frames)]
    assert ups[3].quality > 0 and ups[5].quality > 0
    bad = ups[4]
    assert bad.health == "interference" and bad.quality == 0 and not bad.valid
    assert np.isnan(bad.altitude) and np.isnan(bad.flow_x) and "a burst" in bad.reason


def test_replay_counts_refused_frames(tmp_path: Path) -> None:
    frames = raw_frames(8)
    frames[3] = raw_frames(1, amplitude="32767", noise="2000")[0]
    frames[6] = frames[5]
    cap = tmp_path / "cap"
    writer = CaptureWriter(cap, open_source("sim://point?profile=40hz&frames=1").cfg_text,
                           CaptureMeta.model_validate({"board": RADAR.board, "role": "down",
                                                       "profile": "40hz"}))
    for d in frames:
        writer.write(d, False)
    writer.close({})
    assert len(list(ReplaySource(cap).raw_frames())) == 8
    out = tmp_path / "out.csv"
    s = replay_capture(cap, out, progress=False)
    assert s.health == {"saturation": 1, "frozen": 1}
    rows = [r.split(",") for r in out.read_text().splitlines()[1:]]
    for i in (3, 6):
        assert rows[i][-1] == "0" and rows[i][-2] == "nan"
    assert int(rows[7][-1]) > 0  # the FIFO continues after refused frames
