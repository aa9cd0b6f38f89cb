"""Source strings end to end: sim -> DCA1000 + sensor emulators -> receiver -> identical cubes."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.radar.chirp import C, RadarConfig
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.recording import record
from onboard_agent.radar.source import Dca1000Source, frames_through_silence
from onboard_agent.sim.radar.catalog import point_scene
from onboard_agent.sim.radar.dca1000_emulator import EmulatedRadar, Impairments
from onboard_agent.sim.radar.source import SimSource, open_source, register_scene, scene_names

DATA = Path(__file__).parent / "data"


def test_point_scene_physics() -> None:
    radar = load_profile("30hz").down
    with open_source("sim://point?profile=30hz&role=down&frames=2&range_m=1.5&noise=0"
                     "&velocity_m_s=0.3") as src:
        frames = list(src.frames())
    cube = frames[0].cube
    # range: beat frequency 2 S R / c -> bin R / dr
    spec = np.abs(np.fft.fft(cube, axis=2)).sum(axis=(0, 1))
    expect_bin = 2 * radar.slope_mhz_us * 1e12 * 1.5 / C * radar.samples / (
        radar.sample_rate_ksps * 1e3)
    assert abs(int(np.argmax(spec)) - expect_bin) <= 1
    # doppler: phase step per loop on one channel is 4 pi v T_loop / lambda
    step = np.angle(np.sum(cube[1:, 0, :] * np.conj(cube[:-1, 0, :])))
    want = 4 * np.pi * 0.3 * radar.loop_time_us * 1e-6 / radar.wavelength_m
    assert step == pytest.approx(want, abs=0.02)
    # after assembly all 12 channels agree (the ODS RX flips are undone)
    assert np.allclose(cube[:, 1], cube[:, 0], atol=2.0)
    assert frames[1].t_end_s - frames[0].t_end_s == pytest.approx(radar.frame_period_ms / 1e3)


def test_scene_registry_and_errors() -> None:
    def flat(radar: RadarConfig, role: str, options: object):
        return lambda k: np.full((radar.loops_per_frame, radar.num_virtual, radar.samples),
                                 float(k) + 1j)
    register_scene("flat-test", flat)
    assert "flat-test" in scene_names() and "point" in scene_names()
    with open_source("sim://flat-test?profile=40hz&role=front&frames=3") as src:
        cubes = [f.cube for f in src.frames()]
        assert src.role == "front" and src.radar.board == "iwr1843boost"
    assert [c[0, 0, 0] for c in cubes] == [0 + 1j, 1 + 1j, 2 + 1j]
    with pytest.raises(ConfigError, match="scheme 'udp'"):
        open_source("udp://x")
    with pytest.raises(ConfigError, match="unknown scene 'nope'"):
        open_source("sim://nope")
    with pytest.raises(ConfigError, match="role='side'"):
        open_source("sim://point?role=side")
    with pytest.raises(ConfigError, match="range_m=900 outside"):
        open_source("sim://point?range_m=900")
    with pytest.raises(ConfigError, match="frames='x'"):
        open_source("sim://point?frames=x")


def sim_bytes(radar: RadarConfig):
    return SimSource(point_scene(radar, "down", {"range_m": "1.1"}), radar, "down").frame_bytes


@pytest.mark.parametrize("cfg", ["6843ods_doppler_v0.cfg", None], ids=["xwr_raw_ros-cfg", "30hz"])
def test_dca1000_source_gives_identical_cubes(cfg: str | None) -> None:
    query = f"cfg={DATA / cfg}&board=xwr6843isk-ods" if cfg else "profile=30hz&role=down"
    with EmulatedRadar("xwr6843isk-ods", sim_bytes, speed=20.0) as rig:
        with open_source(rig.url(query + "&frames=8")) as src:
            got = list(src.frames())
            stats = src.stats()
            radar = src.radar
        assert not rig.sensor.running  # the source stopped the sensor on close
        assert not rig.dca.recording
    truth = SimSource(point_scene(radar, "down", {"range_m": "1.1"}), radar, "down", 8)
    expect = list(truth.frames())
    assert [f.index for f in got] == list(range(8))
    for g, e in zip(got, expect, strict=True):
        assert np.array_equal(g.cube, e.cube) and g.complete and not g.has_gaps
        assert g.t_end_s == e.t_end_s
    assert stats["lost_packets"] == 0 and stats["frames_complete"] >= 8


def test_dca1000_record_with_loss_flags_frames(tmp_path: Path) -> None:
    imp = Impairments(loss=0.01, seed=3)
    with EmulatedRadar("xwr6843isk-ods", sim_bytes, speed=None, impairments=imp) as rig, \
            open_source(rig.url("profile=30hz&role=down&frames=30")) as src:
        w = record(src, tmp_path / "cap")
    assert w.frames == 30 and w.flagged > 0
    with open_source(f"replay://{tmp_path / 'cap'}") as rep:
        assert sum(1 for _ in rep.frames()) == 30
        assert rep.cfg_text == src.cfg_text


def test_dead_dca1000_is_a_clear_error() -> None:
    from onboard_agent.sim.radar.dca1000_emulator import Dca1000Emulator, free_udp_port

    with Dca1000Emulator(("127.0.0.1", free_udp_port()), mute=True) as emu:
        host, port = emu.config_address
        with pytest.raises(UserError, match="did not answer SYSTEM_CONNECT"):
            open_source(f"dca1000://{host}:{port}?host=127.0.0.1&config_port=0"
                        f"&data_port={free_udp_port()}&timeout_s=0.1")


def test_no_data_is_a_clear_error() -> None:
    # the DCA1000 answers but the radar is never started (no cli=): no packets arrive
    from onboard_agent.sim.radar.dca1000_emulator import Dca1000Emulator, free_udp_port

    port = free_udp_port()
    with Dca1000Emulator(("127.0.0.1", port)) as emu:
        host, cport = emu.config_address
        with open_source(f"dca1000://{host}:{cport}?host=127.0.0.1&config_port=0"
                         f"&data_port={port}&timeout_s=0.2") as src, \
                pytest.raises(UserError, match=r"no radar data for 0.2 s.*0 packets"):
            next(iter(src.frames()))


def quiet_once(after: int, seconds: float):
    """LVDS frame bytes that go quiet for ``seconds`` before frame ``after`` (a cable or
    DCA1000 hiccup: the emulator streams nothing meanwhile)."""
    def frames_for(radar: RadarConfig):
        frames = sim_bytes(radar)

        def frame(k: int) -> bytes:
            if k == after:
                time.sleep(seconds)
            return frames(k)
        return frame
    return frames_for


def test_a_silence_is_reported_once_and_waited_out() -> None:
    silences: list[UserError] = []
    resumed: list[float] = []
    with EmulatedRadar("xwr6843isk-ods", quiet_once(5, 1.0), speed=20.0) as rig, \
            open_source(rig.url("profile=30hz&role=down&frames=12&timeout_s=0.2")) as src:
        got = [raw.index for raw in frames_through_silence(
            src, threading.Event(), silences.append, resumed.append)]
    assert got == list(range(12))  # nothing lost, nothing twice, and the count holds
    assert len(silences) == 1 and "no radar data for 0.2 s" in str(silences[0])
    assert len(resumed) == 1 and 0.8 < resumed[0] < 2.0


def test_replay_realtime_paces_frames(tmp_path: Path) -> None:
    with open_source("sim://point?profile=50hz&role=down&frames=5") as src:
        record(src, tmp_path / "c")
    t0 = time.monotonic()
    with open_source(f"replay://{tmp_path / 'c'}?realtime=1") as rep:
        ends = [f.t_end_s for f in rep.frames()]
    took = time.monotonic() - t0
    assert took >= ends[-1] - 0.005
    t0 = time.monotonic()
    with open_source(f"replay://{tmp_path / 'c'}") as rep:
        assert len(list(rep.frames())) == 5
    assert time.monotonic() - t0 < ends[-1]


def test_replayed_capture_streams_through_the_emulator(tmp_path: Path) -> None:
    with open_source("sim://point?profile=15hz&role=front&frames=4&range_m=3") as src:
        record(src, tmp_path / "c")
    with open_source(f"replay://{tmp_path / 'c'}") as rep:
        raws = [f.data for f in rep.raw_frames()]
        expect = [f.cube for f in rep.frames()]

    def from_capture(radar: RadarConfig):
        assert radar.bytes_per_frame == len(raws[0])
        return lambda k: raws[k % len(raws)]

    with EmulatedRadar("iwr1843boost", from_capture, speed=30.0) as rig, \
            open_source(rig.url(f"cfg={tmp_path / 'c' / 'radar.cfg'}&role=front&frames=8")) as live:
        got = [f.cube for f in live.frames()]
    assert len(got) == 8
    for k, g in enumerate(got):
        assert np.array_equal(g, expect[k % 4])


def test_emulated_rig_runs_as_its_own_process() -> None:
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "onboard_agent.sim.radar.dca1000_emulator", "--speed", "10",
         "--board", "iwr1843boost", "--role", "front"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        url = proc.stdout.readline().strip()
        assert url.startswith("dca1000://127.0.0.1:") and "role=front" in url
        with open_source(url + "&frames=3") as src:
            frames = list(src.frames())
        assert [f.index for f in frames] == [0, 1, 2] and src.radar.board == "iwr1843boost"
    finally:
        proc.terminate()
        proc.wait(10)


def test_fpga_async_status_is_collected() -> None:
    with EmulatedRadar("xwr6843isk-ods", sim_bytes, speed=20.0) as rig, \
            open_source(rig.url("profile=30hz&role=down&frames=6")) as src:
        it = iter(src.frames())
        next(it)
        rig.dca.send_async(0x0080)  # DDR full
        time.sleep(0.05)
        rest = list(it)
        assert len(rest) == 5
        assert src.stats()["fpga_async_status"] == 1
        assert isinstance(src, Dca1000Source) and src.control.async_status == [0x0080]
