"""Calibration from a corner-reflector capture: a simulated board with known channel errors
and range bias, recovered by `batmobility calibrate`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from batmobility.cli import app
from onboard_agent.errors import UserError
from onboard_agent.radar.calibration import measure
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.recording import record
from onboard_agent.sim.radar.catalog import point_scene
from onboard_agent.sim.radar.source import SimSource

TRUE_RANGE_M = 1.5


def board_errors(seed: int) -> np.ndarray:
    """12 complex channel errors (index TXphys * 4 + RXphys): gain 0.6-1.4, any phase."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.6, 1.4, 12) * np.exp(1j * rng.uniform(-np.pi, np.pi, 12))


def erroneous_board(radar: RadarConfig, errors: np.ndarray, bias_m: float, frames: int,
                    seed: int) -> SimSource:
    """A radar whose channels multiply the signal by ``errors`` and whose range reads
    ``bias_m`` long: the exact compensation is 1 / errors, which the simulator inverts."""
    comp = 1.0 / errors
    true_cal = radar.model_copy(update={
        "rx_phase_comp": tuple(float(v) for c in comp for v in (c.real, c.imag))})
    opts = {"range_m": str(TRUE_RANGE_M + bias_m), "amplitude": "1500", "noise": "6",
            "seed": str(seed)}
    return SimSource(point_scene(true_cal, "down", opts), true_cal, "down", frames)


def assert_recovered(comp: tuple[float, ...], errors: np.ndarray) -> None:
    got = np.asarray(comp).reshape(12, 2) @ np.array([1.0, 1j])
    ratio = got * errors  # = min |e| exp(j phi) for a perfect estimate: one common factor
    ratio = ratio * np.exp(-1j * np.angle(ratio[0]))  # TX0 RX0 is the phase reference
    phase_err = np.degrees(np.abs(np.angle(ratio)))
    assert phase_err.max() < 2.0, phase_err
    assert np.abs(ratio).max() / np.abs(ratio).min() < 1.02
    assert np.abs(got).max() <= 1.0 + 1e-4  # the SDK's normalisation (5 decimals printed)


@pytest.mark.parametrize("seed, bias_m", [(1, 0.043), (2, -0.12), (3, 0.0)])
def test_known_calibration_is_recovered(seed: int, bias_m: float) -> None:
    radar = load_profile("40hz").down  # xWR6843ISK-ODS: board RX flips, TX order 1, 2, 4
    errors = board_errors(seed)
    src = erroneous_board(radar, errors, bias_m, 4, seed)
    cal = measure(src.raw_frames(), radar, TRUE_RANGE_M, search_window_m=0.4)
    assert cal.range_bias_m == pytest.approx(bias_m, abs=0.01)
    assert cal.frames == 4 and cal.snr_db > 40
    assert_recovered(cal.rx_phase_comp, errors)


def test_chirp_order_maps_to_physical_tx() -> None:
    """With chirps TX0, TX2, TX1 the coefficients still land at TXphys * 4 + RXphys."""
    radar = load_profile("40hz").down.model_copy(update={"tx_order": [1, 4, 2]})
    errors = board_errors(7)
    cal = measure(erroneous_board(radar, errors, 0.02, 2, 7).raw_frames(), radar, TRUE_RANGE_M)
    assert_recovered(cal.rx_phase_comp, errors)


def test_no_reflector_in_the_window_is_a_clear_error() -> None:
    radar = load_profile("40hz").down
    src = erroneous_board(radar, board_errors(1), 0.0, 1, 1)
    with pytest.raises(UserError, match=r"no reflector peak within 3 \+- 0.1 m"):
        measure(src.raw_frames(), radar, 3.0)


def test_calibrate_cli_prints_the_line_and_writes_the_profile(tmp_path: Path) -> None:
    radar = load_profile("40hz").down
    errors = board_errors(4)
    cap = tmp_path / "reflector"
    record(erroneous_board(radar, errors, 0.05, 3, 4), cap, max_frames=3)
    # the user's cfg is uncalibrated: the capture must not carry the answer
    (cap / "radar.cfg").write_text(
        (cap / "radar.cfg").read_text().replace(
            next(line for line in (cap / "radar.cfg").read_text().splitlines()
                 if line.startswith("compRangeBiasAndRxChanPhase")),
            "compRangeBiasAndRxChanPhase 0 " + " ".join(["1 0"] * 12)))
    out = tmp_path / "40hz_cal.toml"
    res = CliRunner().invoke(app, ["calibrate", str(cap), "--reflector-range", "1.5",
                                   "--profile", "40hz", "--out-profile", str(out)])
    assert res.exit_code == 0, res.output
    line = next(x for x in res.output.splitlines() if x.startswith("compRange"))
    nums = [float(v) for v in line.split()[1:]]
    assert len(nums) == 25 and nums[0] == pytest.approx(0.05, abs=0.01)
    assert_recovered(tuple(nums[1:]), errors)
    cal = load_profile(out)
    assert cal.down.range_bias_m == pytest.approx(nums[0], abs=1e-4)
    assert_recovered(cal.down.rx_phase_comp, errors)
    assert cal.front == load_profile("40hz").front
