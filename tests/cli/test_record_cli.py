"""`batmobility record` and `batmobility capture` as a user runs them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from helpers import run_cli

from onboard_agent.sim.radar.source import open_source


def test_record_then_replay_from_the_cli(tmp_path: Path) -> None:
    src = "sim://point?profile=50hz&role=front&range_m=2.0"
    res = run_cli("record", "--source", src, "--out", str(tmp_path / "c"), "--frames", "7")
    assert res.returncode == 0, res.stderr
    assert "7 frames (0 with zero-filled gaps)" in res.stdout
    res = run_cli("capture", str(tmp_path / "c"))
    assert res.returncode == 0, res.stderr
    assert "board iwr1843boost, role front, profile 50hz, iq_layout lvds" in res.stdout
    assert "7 frames" in res.stdout
    with open_source(src + "&frames=7") as live, open_source(f"replay://{tmp_path / 'c'}") as rep:
        for a, b in zip(live.frames(), rep.frames(), strict=True):
            assert np.array_equal(a.cube, b.cube)


def test_user_errors_are_one_line(tmp_path: Path) -> None:
    res = run_cli("record", "--source", "sim://point", "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "--frames or --duration" in res.stderr
    assert "Traceback" not in res.stderr
    res = run_cli("record", "--source", "tcp://1.2.3.4", "--out", str(tmp_path / "y"),
                  "--frames", "1")
    assert res.returncode == 2 and "scheme 'tcp'" in res.stderr
    res = run_cli("capture", str(tmp_path / "none"))
    assert res.returncode == 2 and "does not exist" in res.stderr
