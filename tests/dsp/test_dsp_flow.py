"""Doppler-angle heatmaps: physics on synthetic cubes, fast == reference, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dsp_synth import at_angle, frame_cube, frames, ground_line, radial_velocity
from helpers import PROFILES, profile

from onboard_agent.dsp import FlowProcessor
from onboard_agent.dsp.reference import ReferenceFlow
from onboard_agent.radar.cube import RadarFrame


def fill(proc: FlowProcessor, cubes: list[np.ndarray]):
    out = None
    for c in cubes:
        out = proc.update(c)
    assert out is not None
    return out


def frames_to_fill(name: str) -> int:
    p = profile(name)
    return math.ceil(p.fifo_loops / p.down.loops_per_frame)


def skewed_angle_deg(theta_deg: float, v_r: float, radar) -> float:
    """Where the 4-element X beam of a point target peaks, TDM slot offset included.

    Elements 0, 1 come from TX slot 0 and 2, 3 from slot 1, one chirp period later, so a
    moving target adds 4 pi v_r T_c / lambda to elements 2, 3 (docs/dsp.md): the heatmap
    keeps that skew, as the artifact does.
    """
    phi = 4 * np.pi * v_r * radar.chirp_period_us * 1e-6 / radar.wavelength_m
    k, slot = np.arange(4), np.array([0, 0, 1, 1])
    s = np.sin(np.deg2rad(np.linspace(-89.0, 89.0, 17801)))
    s0 = np.sin(np.deg2rad(theta_deg))
    beam = np.abs(np.exp(1j * np.pi * np.outer(s - s0, k) + 1j * phi * slot).sum(axis=1))
    return float(np.rad2deg(np.arcsin(s[np.argmax(beam)])))


def angle_cell(proc: FlowProcessor, theta_deg: float) -> tuple[int, float]:
    """Output column whose area covers ``theta_deg``, and the distance to its edges (deg)."""
    step = proc.angles_deg[1] - proc.angles_deg[0]
    x = (theta_deg - proc.angles_deg[0]) / step + 0.5  # continuous input-pixel coordinate
    width = proc.angles_deg.size / proc.col_angles_deg.size
    col = int(x // width)
    edge = min(x - col * width, (col + 1) * width - x) * step
    return col, float(edge)


@pytest.mark.parametrize("name", PROFILES)
@pytest.mark.parametrize("sign", [1, -1])
def test_point_scatterer_peaks_in_its_cell(name: str, sign: int) -> None:
    p = profile(name)
    proc = FlowProcessor(p)
    m, n = p.flow.heatmap_rows, p.flow.heatmap_cols
    row = m // 2 + sign * max(1, m // 12)
    f_d = proc.row_doppler_hz[row]
    v_r = f_d * p.down.wavelength_m / 2.0
    col = n - 1 - n // 4  # off-centre toward +X
    centre = float(proc.col_angles_deg[col])
    theta = centre
    for _ in range(3):  # place the target so that its skewed beam peaks mid-cell
        theta += centre - skewed_angle_deg(theta, v_r, p.down)
    cell, margin = angle_cell(proc, skewed_angle_deg(theta, v_r, p.down))
    assert cell == col and margin > 1.0
    target = radial_velocity(at_angle(1.2, theta, amplitude=20.0), v_r)
    res = fill(proc, frames(p.down, [target], frames_to_fill(name), noise_std=2.0))
    assert res.valid and res.heatmap is not None
    hm = res.heatmap
    assert hm.shape == p.heatmap_shape and hm.dtype == np.float32
    assert np.unravel_index(np.argmax(hm[0]), hm[0].shape) == (row, col)
    # Y sees the same doppler near broadside (the target lies in the X-Z plane)
    r_y, c_y = np.unravel_index(np.argmax(hm[1]), hm[1].shape)
    assert r_y == row and abs(proc.col_angles_deg[c_y]) <= 12.0
    # approaching targets sit below the centre row, receding above (docs/dsp.md)
    assert (row - m // 2) * sign > 0 and np.sign(f_d) == sign


def ridge_slope(proc: FlowProcessor, hm: np.ndarray) -> float:
    """Doppler (Hz) of each angle column's maximum, fitted as slope * sin(theta)."""
    ridge = proc.row_doppler_hz[np.argmax(hm, axis=0)]
    s = np.sin(np.deg2rad(proc.col_angles_deg))
    keep = np.abs(proc.col_angles_deg) <= 45.0
    return float(np.polyfit(s[keep], ridge[keep], 1)[0])


def doppler_asymmetry(proc: FlowProcessor, hm: np.ndarray) -> float:
    """Mean doppler centroid (Hz) right of +15 deg minus left of -15 deg."""
    w = hm - hm.min()
    centroid = (w * proc.row_doppler_hz[:, None]).sum(axis=0) / w.sum(axis=0)
    a = proc.col_angles_deg
    return float(centroid[a > 15].mean() - centroid[a < -15].mean())


@pytest.mark.parametrize("name", ["15hz", "40hz"])
@pytest.mark.parametrize("axis", ["x", "y"])
def test_vsin_curve_scales_with_speed(name: str, axis: str) -> None:
    """A floor moving past the radar draws f_d = -(2 v / lambda) sin(theta) on the axis of
    motion; its amplitude doubles with the speed; the other axis shows no such curve."""
    p = profile(name)
    chan, other = (0, 1) if axis == "x" else (1, 0)
    slopes, others = [], []
    for v in (0.4, 0.8):
        vel = (-v, 0.0, 0.0) if axis == "x" else (0.0, -v, 0.0)  # radar moves +v
        floor = ground_line(1.0, vel, axis=axis)
        proc = FlowProcessor(p)
        hm = fill(proc, frames(p.down, floor, frames_to_fill(name), noise_std=1.0)).heatmap
        assert hm is not None
        slopes.append(ridge_slope(proc, hm[chan]))
        others.append((doppler_asymmetry(proc, hm[chan]), doppler_asymmetry(proc, hm[other])))
    expected = [-2 * v / p.down.wavelength_m for v in (0.4, 0.8)]
    for got, want in zip(slopes, expected, strict=True):
        assert want * 1.15 < got < want * 0.8  # negative: ahead of the motion approaches
    assert slopes[1] / slopes[0] == pytest.approx(2.0, rel=0.15)
    for along, across in others:  # the axis of motion tilts, the other one does not
        assert along < 0 and abs(across) < 0.2 * abs(along)


@pytest.mark.parametrize("name", PROFILES)
def test_fast_equals_reference(name: str) -> None:
    p = profile(name)
    rng = np.random.default_rng(3)
    scat = [
        radial_velocity(at_angle(1.0, 20.0, amplitude=30.0), 0.3),
        radial_velocity(at_angle(2.1, -35.0, "y", amplitude=15.0), -0.6),
        at_angle(0.05, 0.0, amplitude=400.0),  # static leakage-like return
    ]
    fast, ref = FlowProcessor(p), ReferenceFlow(p)
    n = frames_to_fill(name) + 3
    loops = p.down.loops_per_frame
    for f in range(n):
        cube = frame_cube(p.down, scat, f, noise_std=5.0, rng=rng)
        if f == n - 2:  # a short batch: the FIFO takes any number of loops
            cube = cube[: loops // 3]
        a, b = fast.update(cube), ref.update(cube)
        assert a.valid == b.valid and a.reason == b.reason and a.fifo_loops == b.fifo_loops
        assert a.altitude.altitude_m == pytest.approx(b.altitude.altitude_m, abs=1e-4, nan_ok=True)
        if a.valid:
            assert a.heatmap is not None and b.heatmap is not None
            np.testing.assert_allclose(a.heatmap, b.heatmap, atol=2e-4)
            assert a.heatmap.min() >= 0.0 and a.heatmap.max() <= 1.0
            assert 0.05 < a.heatmap.mean() < 0.95  # the window [lo, hi] is exercised


def test_fifo_fill_and_batch_limits() -> None:
    p = profile("40hz")
    proc = FlowProcessor(p)
    scat = [radial_velocity(at_angle(1.0, 10.0), 0.2)]
    cube = frame_cube(p.down, scat, 0, noise_std=2.0)
    first = proc.update(cube)
    assert not first.valid and first.heatmap is None and "FIFO filling" in first.reason
    assert first.fifo_loops == p.down.loops_per_frame and first.altitude.valid
    big = np.concatenate(frames(p.down, scat, frames_to_fill("40hz"), noise_std=2.0))
    over = proc.update(big[: p.fifo_loops])
    assert over.valid and over.fifo_loops == p.fifo_loops
    too_big = proc.update(np.concatenate([big, big]))
    assert not too_big.valid and f"allows 1..{p.fifo_loops}" in too_big.reason
    proc.reset()
    again = proc.update(cube)
    assert not again.valid and again.fifo_loops == p.down.loops_per_frame


def bad_cases(p) -> list[tuple[object, bool, str]]:
    good = frame_cube(p.down, [at_angle(1.0, 0.0)], 0, noise_std=1.0)
    nan = good.copy()
    nan[3, 5, 17] = np.nan
    inf = good.copy()
    inf[0, 11, 63] = complex(np.inf, 0)
    return [
        (good, True, "gappy"),
        (good.astype(np.complex128), False, "dtype complex128"),
        (good.real.copy(), False, "dtype float32"),
        (good[:, :8], False, "8 channels, the profile needs 12"),
        (good[:, :, :32], False, "32 samples per chirp"),
        (good[0], False, "2 dimensions"),
        (np.zeros_like(good), False, "all samples are zero"),
        (nan, False, "NaN or inf"),
        (inf, False, "NaN or inf"),
        ([[1, 2]], False, "expected a numpy array"),
    ]


@pytest.mark.filterwarnings("ignore:invalid value encountered")
@pytest.mark.parametrize("case", range(10))
def test_bad_input_is_skipped_with_reason_and_leaves_fifo_alone(case: int) -> None:
    p = profile("50hz")
    cube, gappy, reason = bad_cases(p)[case]
    scat = [radial_velocity(at_angle(1.0, 15.0), 0.25)]
    good = frames(p.down, scat, frames_to_fill("50hz") + 1, noise_std=2.0)
    clean, dirty = FlowProcessor(p), FlowProcessor(p)
    for i, c in enumerate(good):
        expect = clean.update(c)
        if i == 1:
            bad = dirty.update(cube, gappy=gappy)  # type: ignore[arg-type]
            assert not bad.valid and bad.heatmap is None and reason in bad.reason
            assert not bad.altitude.valid and bad.altitude.reason == bad.reason
        got = dirty.update(c)
        assert got.valid == expect.valid
        if got.valid:
            np.testing.assert_array_equal(got.heatmap, expect.heatmap)
    ref = ReferenceFlow(p).update(cube, gappy=gappy)  # type: ignore[arg-type]
    assert not ref.valid and reason in ref.reason


def test_update_frame_marks_zero_filled_frames_gappy() -> None:
    p = profile("30hz")
    proc = FlowProcessor(p)
    cube = frame_cube(p.down, [at_angle(1.0, 0.0)], 0, noise_std=1.0)
    lost = proc.update_frame(RadarFrame(cube, 0, 0.03, zero_filled_bytes=1456))
    assert not lost.valid and "gappy" in lost.reason and lost.fifo_loops == 0
    short = proc.update_frame(RadarFrame(cube, 0, 0.03, complete=False))
    assert "gappy" in short.reason
    ok = proc.update_frame(RadarFrame(cube, 0, 0.03))
    assert ok.fifo_loops == p.down.loops_per_frame


def test_stage_times_are_recorded() -> None:
    p = profile("50hz")
    proc = FlowProcessor(p)
    fill(proc, frames(p.down, [at_angle(1.0, 0.0)], frames_to_fill("50hz"), noise_std=1.0))
    assert (proc.stage_ns > 0).all()
