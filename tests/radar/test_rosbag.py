"""ROS bags of RadarFrameFull (xwr_raw_ros) as a replay source: ROS 1, ROS 2 sqlite3 and MCAP,
written with the rosbags package from a simulated capture's own frame bytes."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from batmobility.cli import app
from onboard_agent.errors import ConfigError, UserError
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.recording import record
from onboard_agent.radar.rosbag import write_bag
from onboard_agent.radar.source import ReplaySource
from onboard_agent.runtime.replay import replay_capture
from onboard_agent.sim.radar.source import open_source

T0_NS = 1_700_000_000_123_456_789  # the driver stamps wall-clock time


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bag") / "cap"
    src = open_source("sim://point?profile=30hz&role=down&frames=9&range_m=1.3"
                      "&velocity_m_s=0.3&noise=2")
    record(src, out, max_frames=9)
    return out


def frames_of(capture: Path) -> tuple[RadarConfig, list[tuple[int, bytes]]]:
    src = ReplaySource(capture)
    period_ns = src.radar.frame_period_ms * 1e6
    # stamps with a few ms of publisher jitter, as a live driver has
    jitter = [0, 3, -2, 4, 1, -3, 2, 0, 5]
    return src.radar, [(T0_NS + round(raw.index * period_ns) + jitter[raw.index] * 10**6,
                        raw.data) for raw in src.raw_frames()]


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_bag_replays_to_the_same_csv_as_its_capture(capture: Path, tmp_path: Path,
                                                     fmt: str) -> None:
    radar, frames = frames_of(capture)
    bag = tmp_path / ("run.bag" if fmt == "ros1" else "run")
    write_bag(bag, radar, frames, fmt)  # type: ignore[arg-type]
    want, got = tmp_path / "capture.csv", tmp_path / "bag.csv"
    replay_capture(capture, want, progress=False)
    s = replay_capture(f"replay://{bag}?cfg={capture / 'radar.cfg'}", got, progress=False)
    assert s.frames == 9 and s.role == "down" and s.profile == "30hz" and s.gappy == 0
    assert got.read_text() == want.read_text()
    assert s.valid >= 6


def test_missing_duplicated_and_reordered_messages_count_like_udp_loss(
        capture: Path, tmp_path: Path) -> None:
    radar, frames = frames_of(capture)
    sent = [frames[i] for i in (0, 1, 3, 2, 4, 4, 6, 7, 8)]  # 5 lost, 2/3 swapped, 4 twice
    bag = tmp_path / "lossy.bag"
    received = [T0_NS + k * 10**6 for k in range(len(sent))]  # bag time: arrival order
    write_bag(bag, radar, sent, "ros1", received_ns=received)
    shutil.copy(capture / "radar.cfg", tmp_path / "lossy.cfg")  # found beside the bag
    src = open_source(f"replay://{bag}")
    got = [(raw.index, raw.zero_filled_bytes) for raw in src.raw_frames()]
    size = radar.bytes_per_frame
    assert got == [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0), (5, size), (6, 0), (7, 0), (8, 0)]
    st = src.stats()
    assert (st["messages"], st["frames"], st["lost_frames"], st["duplicates"],
            st["reordered"], st["late"]) == (9, 9, 1, 1, 1, 0)
    src.close()
    out = tmp_path / "lossy.csv"
    s = replay_capture(bag, out, progress=False)
    rows = out.read_text().splitlines()[1:]
    assert s.frames == 9 and s.gappy == 1
    assert rows[5].split(",")[-1] == "0" and rows[5].split(",")[2] == "nan"


def test_cfg_that_contradicts_the_messages_is_refused(capture: Path, tmp_path: Path) -> None:
    radar, frames = frames_of(capture)
    bag = tmp_path / "run.bag"
    write_bag(bag, radar, frames[:2], "ros1")
    with pytest.raises(ConfigError, match="lack startFreq"):
        open_source(f"replay://{bag}")
    with pytest.raises(ConfigError) as err:
        open_source(f"replay://{bag}?profile=40hz&role=down")
    msg = str(err.value)
    assert "frame_time = 33.33333206 ms but the cfg has frameCfg framePeriodicity 25 ms" in msg
    assert "chirp_time = 250 us but the cfg has profileCfg idleTime + rampEndTime 220 us" in msg
    assert "shape [132, 4, 64] but the cfg gives (chirps, rx, samples) [111, 4, 64]" in msg


def test_zero_header_stamps_use_the_bag_time(capture: Path, tmp_path: Path) -> None:
    """The driver leaves RadarFrameFull's header unset; frames then come from record times."""
    radar, frames = frames_of(capture)
    bag = tmp_path / "nostamp"
    write_bag(bag, radar, [(0, data) for _, data in frames[:4]], "sqlite3",
              received_ns=[t for t, _ in frames[:2] + frames[3:5]])
    src = open_source(f"replay://{bag}?cfg={capture / 'radar.cfg'}")
    assert [(raw.index, raw.zero_filled_bytes > 0) for raw in src.raw_frames()] == [
        (0, False), (1, False), (2, True), (3, False), (4, False)]
    src.close()


def test_topic_selection(capture: Path, tmp_path: Path) -> None:
    radar, frames = frames_of(capture)
    bag = tmp_path / "two"
    write_bag(bag, radar, frames[:3], "mcap", topic="/radar_down")
    cfg = capture / "radar.cfg"
    with pytest.raises(UserError, match=r"no RadarFrameFull messages on topic '/x' "
                                        r"\(RadarFrameFull topics: /radar_down\)"):
        open_source(f"replay://{bag}?cfg={cfg}&topic=/x")
    src = open_source(f"replay://{bag}?cfg={cfg}&topic=/radar_down")
    assert [raw.index for raw in src.raw_frames()] == [0, 1, 2]
    src.close()


@pytest.mark.parametrize("fmt, name", [("ros1", "run.bag"), ("ros2", "run")])
def test_record_format_bag_replays_like_a_capture(tmp_path: Path, fmt: str, name: str) -> None:
    src = "sim://point?profile=30hz&role=down&velocity_m_s=0.3&range_m=1.3&noise=2"
    runner = CliRunner()
    res = runner.invoke(app, ["record", "--source", src, "--frames", "7", "--format", fmt,
                              "--out", str(tmp_path / name)])
    assert res.exit_code == 0, res.output
    assert "7 RadarFrameFull messages (0 frames with gaps left out)" in res.output
    res = runner.invoke(app, ["record", "--source", src, "--frames", "7",
                              "--out", str(tmp_path / "cap")])
    assert res.exit_code == 0, res.output
    a, b = tmp_path / "bag.csv", tmp_path / "cap.csv"
    replay_capture(tmp_path / name, a, progress=False)  # the cfg beside / inside the bag
    replay_capture(tmp_path / "cap", b, progress=False)
    assert a.read_text() == b.read_text()
    again = runner.invoke(app, ["record", "--source", src, "--frames", "1", "--format", fmt,
                                "--out", str(tmp_path / name)])
    assert isinstance(again.exception, UserError)  # main() prints it as one line, exit 2
    assert "already exists; bags are never overwritten" in str(again.exception)
