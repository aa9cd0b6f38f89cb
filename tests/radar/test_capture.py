"""Capture folders: record -> replay equality, every iq_layout, truncation, crash, disk errors."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.errors import ConfigError
from onboard_agent.radar.capture import CaptureError, CaptureMeta, CaptureReader, CaptureWriter
from onboard_agent.radar.cfg import cfg_text
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import cube_shape, decode_frame, encode_frame
from onboard_agent.radar.recording import record
from onboard_agent.sim.radar.source import open_source

DOWN = load_profile("30hz").down
CFG = cfg_text(DOWN)


def adc_frames(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    shape = cube_shape(DOWN)
    return [(rng.integers(-2000, 2000, shape) + 1j * rng.integers(-2000, 2000, shape))
            .astype(np.complex64) for _ in range(n)]


def folder(path: Path, layout: str, files: dict[str, bytes], cfg: str = CFG) -> Path:
    path.mkdir()
    (path / "radar.cfg").write_text(cfg)
    (path / "capture.toml").write_text(
        f'board = "xwr6843isk-ods"\nrole = "down"\niq_layout = "{layout}"\n')
    for name, data in files.items():
        (path / name).write_bytes(data)
    return path


def test_record_replay_equality(tmp_path: Path) -> None:
    with open_source("sim://point?profile=30hz&role=down&frames=6&range_m=1.2") as src:
        expect = [f.cube for f in src.frames()]
    with open_source("sim://point?profile=30hz&role=down&frames=6&range_m=1.2") as src:
        w = record(src, tmp_path / "cap", notes="unit test")
    assert w.frames == 6
    meta = CaptureReader(tmp_path / "cap").meta
    assert meta.board == "xwr6843isk-ods" and meta.role == "down" and meta.profile == "30hz"
    assert meta.stats["frames"] == 6 and meta.start_time is not None
    with open_source(f"replay://{tmp_path / 'cap'}") as rep:
        got = list(rep.frames())
        assert rep.radar.bytes_per_frame == DOWN.bytes_per_frame
    assert [f.index for f in got] == list(range(6))
    for g, e in zip(got, expect, strict=True):
        assert np.array_equal(g.cube, e) and g.complete and not g.has_gaps


def test_files_split_on_frames_and_concatenate_in_natural_order(tmp_path: Path) -> None:
    raws = [encode_frame(c, DOWN) for c in adc_frames(12)]
    meta = CaptureMeta(board="xwr6843isk-ods", role="down")
    w = CaptureWriter(tmp_path / "c", CFG, meta, max_file_bytes=DOWN.bytes_per_frame)
    for r in raws:
        w.write(r)
    w.close()
    names = sorted(p.name for p in (tmp_path / "c").glob("*.bin"))
    assert len(names) == 12 and "adc_data_Raw_10.bin" in names
    got = [f.data for f in CaptureReader(tmp_path / "c").raw_frames()]
    assert got == raws


def test_truncated_file_keeps_earlier_frames(tmp_path: Path) -> None:
    raws = [encode_frame(c, DOWN) for c in adc_frames(3)]
    data = b"".join(raws)[: -1000]
    rd = CaptureReader(folder(tmp_path / "t", "lvds", {"adc_data_Raw_0.bin": data}))
    frames = list(rd.raw_frames())
    assert [f.data for f in frames[:2]] == raws[:2]
    last = frames[2]
    assert not last.complete and last.zero_filled_bytes == 1000
    assert last.data[:-1000] == raws[2][:-1000] and not any(last.data[-1000:])
    assert "zero-padded" in rd.warnings[0]


def test_dca1000_cli_layout(tmp_path: Path) -> None:
    # CLI reorderEnable=1 with SDK swap=1 gives s[k] = d[2k+1] + j d[2k] (docs/radar-io.md)
    cubes = adc_frames(2)
    words = []
    for c in cubes:
        d = np.empty(c.size * 2, np.int16)
        d[0::2] = c.imag.reshape(-1)
        d[1::2] = c.real.reshape(-1)
        words.append(d.tobytes())
    rd = CaptureReader(folder(tmp_path / "cli", "dca1000-cli", {"x_Raw_0.bin": b"".join(words)}))
    got = [decode_frame(f.data, rd.radar) for f in rd.raw_frames()]
    assert all(np.array_equal(g, c) for g, c in zip(got, cubes, strict=True))


def studio_records(stream: bytes, drop: int | None = None) -> bytes:
    out = []
    for i, off in enumerate(range(0, len(stream), 1456)):
        payload = stream[off : off + 1456]
        if i == drop:
            continue
        out.append(struct.pack("<II", i + 1, len(payload)) + off.to_bytes(6, "little") + payload)
    return b"".join(out)


def test_studio_layouts(tmp_path: Path) -> None:
    raws = [encode_frame(c, DOWN) for c in adc_frames(3)]
    stream = b"".join(raws)
    files = {"adc_data_Raw_0.bin": studio_records(stream, drop=40), "adc_data.bin": stream}
    post = CaptureReader(folder(tmp_path / "s", "studio", files))
    assert [f.data for f in post.raw_frames()] == raws
    clash = folder(tmp_path / "clash", "lvds", {"adc_data_Raw_0.bin": files["adc_data_Raw_0.bin"]})
    assert "starts like an mmWave Studio packet dump" in CaptureReader(clash).warnings[0]
    (tmp_path / "s" / "capture.toml").write_text(
        'board = "xwr6843isk-ods"\nrole = "down"\niq_layout = "studio-raw"\n')
    raw = CaptureReader(tmp_path / "s")
    frames = list(raw.raw_frames())
    assert [f.index for f in frames] == [0, 1, 2]
    lost = 40 * 1456 // DOWN.bytes_per_frame
    for f in frames:
        if f.index == lost:
            assert f.zero_filled_bytes == 1456 and f.data != raws[f.index]
        else:
            assert f.data == raws[f.index] and f.zero_filled_bytes == 0
    assert raw.stats.lost_packets == 1


def test_bad_folders(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="does not exist"):
        CaptureReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CaptureError, match=r"capture\.toml is missing"):
        CaptureReader(tmp_path / "empty")
    nocfg = CFG.replace("frameCfg", "%frameCfg")
    with pytest.raises(ConfigError, match=r"missing required command.*frameCfg"):
        CaptureReader(folder(tmp_path / "bad", "lvds", {"a.bin": b"\0" * 8}, cfg=nocfg))
    header = CFG.replace("lvdsStreamCfg -1 0 1 0", "lvdsStreamCfg -1 1 1 0")
    assert header != CFG
    with pytest.raises(ConfigError, match="enableHeader 1"):
        CaptureReader(folder(tmp_path / "hsi", "lvds", {"a.bin": b"\0" * 8}, cfg=header))
    with pytest.raises(CaptureError, match="no raw"):
        CaptureReader(folder(tmp_path / "nobin", "lvds", {}))
    with pytest.raises(ConfigError, match="iq_layout"):
        p = folder(tmp_path / "lay", "lvds", {"a.bin": b""})
        (p / "capture.toml").write_text('board = "xwr6843isk-ods"\nrole = "down"\n'
                                        'iq_layout = "weird"\n')
        CaptureReader(p)


def test_write_errors_are_reported(tmp_path: Path) -> None:
    meta = CaptureMeta(board="xwr6843isk-ods", role="down")
    (tmp_path / "file").write_text("x")
    with pytest.raises(CaptureError, match="cannot create"):
        CaptureWriter(tmp_path / "file" / "cap", CFG, meta)
    with pytest.raises(CaptureError, match="not empty"):
        CaptureWriter(tmp_path, CFG, meta)
    w = CaptureWriter(tmp_path / "full", CFG, meta)
    os.symlink("/dev/full", tmp_path / "full" / "adc_data_Raw_0.bin")
    with pytest.raises(CaptureError, match="No space left"):
        w.write(b"\0" * DOWN.bytes_per_frame)


def test_killed_recorder_leaves_a_replayable_folder(tmp_path: Path) -> None:
    out = tmp_path / "crash"
    code = (
        "from pathlib import Path\n"
        "from onboard_agent.radar.recording import record\n"
        "from onboard_agent.sim.radar.source import open_source\n"
        "src = open_source('sim://point?profile=30hz&role=down&realtime=1')\n"
        f"record(src, Path({str(out)!r}))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        raw = out / "adc_data_Raw_0.bin"
        if raw.exists() and raw.stat().st_size >= 5 * DOWN.bytes_per_frame:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    rd = CaptureReader(out)
    frames = list(rd.frames())
    assert len(frames) >= 5
    asm = CubeAssembler(rd.radar)
    assert all(f.complete for f in frames[:-1])
    assert frames[0].cube.shape == asm.shape


@settings(max_examples=25, deadline=None)
@given(cut=st.integers(1, 3 * DOWN.bytes_per_frame - 1))
def test_any_truncation_keeps_whole_frames(tmp_path_factory: pytest.TempPathFactory,
                                           cut: int) -> None:
    raws = [encode_frame(c, DOWN) for c in adc_frames(3, seed=5)]
    data = b"".join(raws)[:cut]
    path = folder(tmp_path_factory.mktemp("cut") / "c", "lvds", {"adc_data_Raw_0.bin": data})
    frames = list(CaptureReader(path).raw_frames())
    whole, rest = divmod(cut, DOWN.bytes_per_frame)
    assert [f.data for f in frames[:whole]] == raws[:whole]
    assert len(frames) == whole + (rest > 0)
    if rest:
        assert not frames[-1].complete
        assert frames[-1].zero_filled_bytes == DOWN.bytes_per_frame - rest
        assert frames[-1].data[:rest] == raws[whole][:rest]
