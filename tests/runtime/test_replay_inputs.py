"""Replay of captures a user brings: cfgs written by TI's tools, other recordings."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from onboard_agent.radar.source import open_source, record
from onboard_agent.runtime.replay import replay_capture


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
