"""Replay of captures a user brings: cfgs written by TI's tools, other recordings."""

from __future__ import annotations

import csv
from pathlib import Path
from urllib.parse import parse_qsl

import numpy as np
import pytest

from onboard_agent.errors import ConfigError
from onboard_agent.radar.recording import record
from onboard_agent.runtime.replay import replay_capture, score_replay
from onboard_agent.sim.radar.catalog import SceneOptions, build_sim
from onboard_agent.sim.radar.simulator import write_truth_csv
from onboard_agent.sim.radar.source import open_source

DATA = Path(__file__).parents[1] / "radar" / "data"
LAB_CFG = DATA / "6843ods_doppler_v0.cfg"


def simulated_capture(out: Path, profile: str, frames: int) -> Path:
    """A capture folder of the boresight point scene, through the DCA1000 byte path."""
    src = open_source(f"sim://point?profile={profile}&role=down&frames={frames}&range_m=1.2"
                      f"&velocity_m_s=0.3&noise=2")
    record(src, out, max_frames=frames)
    return out


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_replay_accepts_the_frame_period_ti_tools_write(tmp_path: Path) -> None:
    """Regression (issue 22): `frameCfg ... 33.333` (TI's three decimals) stopped replay of
    a 30hz capture with 'frame_period_ms 33.333 (stream) != 33.333333333333336'."""
    cap = simulated_capture(tmp_path / "down", "30hz", 8)
    exact = tmp_path / "exact.csv"
    replay_capture(cap, exact, progress=False)
    cfg = cap / "radar.cfg"
    lines = cfg.read_text().splitlines()
    (i,) = [k for k, line in enumerate(lines) if line.startswith("frameCfg ")]
    args = lines[i].split()
    assert args[5] == "33.333333333333336"
    args[5] = "33.333"
    lines[i] = " ".join(args)
    cfg.write_text("\n".join(lines) + "\n")
    ti = tmp_path / "ti.csv"
    summary = replay_capture(cap, ti, progress=False)
    assert summary.profile == "30hz" and summary.frames == 8
    a, b = read_rows(exact), read_rows(ti)
    assert len(a) == len(b) == 8
    for ra, rb in zip(a, b, strict=True):
        assert float(rb["t"]) == pytest.approx(float(ra["t"]), abs=1e-5)
        assert {k: v for k, v in ra.items() if k != "t"} == {
            k: v for k, v in rb.items() if k != "t"}


def test_the_authors_lab_cfg_replays_end_to_end(tmp_path: Path) -> None:
    """A capture made with xwr_raw_ros's 6843ods_doppler_v0.cfg (20 loops of 1.5 ms, 33 ms
    frames, v_max 0.80 m/s, range bias -0.12 m) matches no profile; replay serves it with the
    30hz model on that model's velocity rows and gets the flow of a simulated carpet."""
    cfg = LAB_CFG.resolve()
    query = f"cfg={cfg}&role=down&motion=steps&seed=3&seconds=2&altitude=1.2"
    src = open_source(f"sim://carpet?{query}")
    cap = tmp_path / "lab"
    writer = record(src, cap, max_frames=36)
    opts = SceneOptions.parse({k: v for k, v in parse_qsl(query) if k not in ("cfg", "role")})
    write_truth_csv(build_sim("carpet", src.radar, "down", opts), writer.frames,
                    cap / "truth.csv")
    out = tmp_path / "lab.csv"
    s = replay_capture(cap, out, progress=False)
    assert s.profile == "cfg" and s.frames == 36 and s.valid >= 30
    scores = score_replay(out, cap / "truth.csv")
    # measured 0.03 / 0.08 m/s (the 30hz model on its own chirps: 0.014 / 0.014); a grid in
    # bins instead of m/s gives 0.15 and more
    assert scores["median_vx"] < 0.12 and scores["median_vy"] < 0.15, scores
    altitude = [float(r["altitude"]) for r in read_rows(out) if r["altitude"] != "nan"]
    assert abs(float(np.median(altitude)) - 1.2) < 0.1  # the cfg's range bias applied


def forward_lab_capture(out: Path, frames: int) -> Path:
    """A simulated wall scene through xwr_raw_ros's 1843_doppler_v0.cfg (128 samples at
    4 Msps, 4.68 cm bins, 20 loops), with its truth.csv."""
    cfg = (DATA / "1843_doppler_v0.cfg").resolve()
    query = f"cfg={cfg}&role=front&motion=sweep&seed=2&seconds={frames / 30 + 0.5}"
    src = open_source(f"sim://wall?{query}")
    writer = record(src, out, max_frames=frames)
    opts = SceneOptions.parse({k: v for k, v in parse_qsl(query) if k not in ("cfg", "role")})
    write_truth_csv(build_sim("wall", src.radar, "front", opts), writer.frames,
                    out / "truth.csv")
    return out


def test_the_authors_forward_cfg_replays_on_the_collision_grid(tmp_path: Path) -> None:
    """The cfg matches no profile; replay serves it on the 30hz collision model's rows."""
    cap = forward_lab_capture(tmp_path / "front", 6)
    out = tmp_path / "f.csv"
    s = replay_capture(cap, out, progress=False)
    assert s.profile == "cfg" and s.role == "front" and s.valid == 6
    for row in read_rows(out):
        assert all(0.0 <= float(row[f"p_{k}"]) <= 1.0 for k in ("left", "center", "right"))


@pytest.mark.slow
def test_the_served_forward_cfg_finds_the_wall(tmp_path: Path) -> None:
    cap = forward_lab_capture(tmp_path / "front", 45)
    out = tmp_path / "f.csv"
    replay_capture(cap, out, progress=False)
    scores = score_replay(out, cap / "truth.csv")
    # measured over 90 frames: 0.97 / 0.99 / 0.92 (the 30hz radar's own chirps on the same
    # scene: 0.92 / 0.99 / 0.94)
    assert min(scores[f"accuracy_{k}"] for k in ("left", "center", "right")) >= 0.8, scores


def test_an_unserved_forward_cfg_is_refused_naming_the_nearest_profile(tmp_path: Path) -> None:
    """1843_range_v0.cfg chirps TX0, TX2, TX1: not the 8-element azimuth array."""
    cfg = (DATA / "1843_range_v0.cfg").resolve()
    cap = tmp_path / "front"
    record(open_source(f"sim://point?cfg={cfg}&role=front&frames=2"), cap, max_frames=2)
    with pytest.raises(ConfigError) as err:
        replay_capture(cap, tmp_path / "f.csv", progress=False)
    msg = str(err.value)
    assert ("matches no shipped profile and the collision model cannot serve this cfg; "
            "nearest profile 30hz: chirpCfg TX order [1, 4, 2]") in msg and "\n" not in msg
