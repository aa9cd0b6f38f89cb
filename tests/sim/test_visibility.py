"""The obstacle-alone SNR behind `batmobility evaluate visibility`: physics and table."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from onboard_agent.dsp.capon import CaponProcessor
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.datasets.visibility import (
    VisibilityTable,
    measure_visibility,
    obstacle_snr_db,
)
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.adc import sample_impairments
from onboard_agent.sim.radar.fmcw import Pose
from onboard_agent.sim.radar.materials import OBSTACLE_MATERIALS, SURFACES
from onboard_agent.sim.radar.obstacles import Panel
from onboard_agent.sim.radar.scenes import FrontScene, body_scatterers
from onboard_agent.sim.radar.simulator import RadarSim
from onboard_agent.sim.radar.surfaces import Plane


def _glass(r: float, turn_deg: float) -> Panel:
    """A 1 m x 1 m glass pane centred straight ahead at ``r`` m, radar height, turned
    ``turn_deg`` about the vertical from facing the radar."""
    t = math.radians(turn_deg)
    along = np.array([math.sin(t), math.cos(t), 0.0])  # facing (along = east) at turn 0
    return Panel(Plane(np.array([r, 0.0, -1.0]), along, np.array([0, 0, 1.0]),
                       OBSTACLE_MATERIALS["glass"], (0.5, 0.5)), "glass",
                 np.random.default_rng(1), 400)


def _snr(panel: Panel, seed: int) -> float:
    prof = load_profile("40hz")
    rng = np.random.default_rng(seed)
    scene = FrontScene([panel], SURFACES["concrete"], rng, body_scatterers(rng))
    traj = motion.constant((0.0, 0.0, 0.0), 1.0, 0.2, mount=motion.MOUNT_FRONT)
    imp = replace(sample_impairments(rng, prof.front, severity=0.0), noise_counts=8.0)
    sim = RadarSim(prof.front, scene, traj, imp, rng)
    assert scene.nearest(Pose.of(traj, 0.0))[0][1] is panel
    return obstacle_snr_db(sim, CaponProcessor(prof), 0, panel, 1, rng)


def test_a_facing_pane_is_strong_and_a_turned_one_weak() -> None:
    """Glass is mirror-like (rms slope 0.02): facing the radar it returns far above the
    noise; turned 60 deg only its weak diffuse part comes back."""
    facing = [_snr(_glass(0.6, 0.0), s) for s in range(3)]
    turned = [_snr(_glass(0.6, 60.0), s) for s in range(3)]
    assert min(facing) > 40.0
    assert max(turned) < min(facing) - 25.0
    assert min(turned) > 6.0  # still above the noise-alone ratio of about 2 dB


def test_measure_visibility_tabulates_obstacle_crops() -> None:
    arrays = measure_visibility("40hz", 77, 3, workers=1)
    n = arrays["crops"].shape[0]
    assert n > 0
    assert arrays["crops"].shape[1:] == (1, 39, 31)
    assert {arrays[k].shape[0] for k in ("material", "distance", "snr_db")} == {n}
    assert set(arrays["material"].tolist()) <= set(OBSTACLE_MATERIALS)
    assert float(arrays["distance"].max()) <= 1.0 and np.isfinite(arrays["snr_db"]).all()
    detected = arrays["snr_db"] > 20.0  # a stand-in model: detects the strong returns only
    lines = VisibilityTable(arrays["material"], arrays["snr_db"], detected).markdown()
    assert lines[0].startswith("| material | obstacle crops | detected |")
    row = lines[2].split(" | ")
    assert row[0] == "| all" and int(row[1]) == n
    assert float(row[2]) == round(float(detected.mean()), 3)


def test_evaluate_visibility_cli_writes_the_table(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", "from batmobility.cli import main; main()", "evaluate",
         "visibility", "--jobs", "2", "--workers", "1", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    md = (tmp_path / "visibility.md").read_text()
    assert "| all |" in md and "models/collision.onnx" in md
    with np.load(tmp_path / "visibility.npz") as z:
        assert z["probability"].shape == z["snr_db"].shape == z["material"].shape
        assert ((z["probability"] >= 0) & (z["probability"] <= 1)).all()
