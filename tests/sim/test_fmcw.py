"""Single point scatterers land in the expected range, doppler and angle bins on both boards,
through the full raw-byte path (simulate -> LVDS bytes -> decode -> cube assembly)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import decode_frame
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.adc import AdcStage
from onboard_agent.sim.radar.fmcw import ANTENNAS, FmcwSynth, Impairments, Pose, Scatterers

PROFILE = load_profile("40hz")


def _point(role: str, rng_m: float, vr: float, u_radar: np.ndarray, noise: float = 2.0,
           seed: int = 0) -> np.ndarray:
    """Calibrated cube (loops, V, samples) of one scatterer seen by a still radar at 1 m."""
    radar = PROFILE.radar(role)
    mount = motion.MOUNT_DOWN if role == "down" else motion.MOUNT_FRONT
    traj = motion.constant((0.0, 0.0, 0.0), 1.0, 0.2, mount=mount)
    rot = traj.rotation(np.array([0.0]))[0]
    u_w = rot @ (u_radar / np.linalg.norm(u_radar))
    p = np.array([0.0, 0.0, -1.0]) + rng_m * u_w
    sc = Scatterers(p[None], (vr * u_w)[None], np.array([0.05 + 0j]))
    cube = FmcwSynth(radar).frame(traj, 0.0, [sc], Impairments())
    raw = AdcStage(radar).encode(cube, Impairments(noise_counts=noise), np.random.default_rng(seed))
    return CubeAssembler(radar).frame_bytes(raw, 0).cube


def _tdm_compensated(cube: np.ndarray, role: str, vr: float) -> np.ndarray:
    """Undo the known motion phase between TX slots (4 pi v m T_c / lambda)."""
    radar = PROFILE.radar(role)
    slot = np.repeat(np.arange(radar.num_tx), radar.num_rx)
    ph = 4 * math.pi * vr * slot * radar.chirp_period_us * 1e-6 / radar.wavelength_m
    return cube * np.exp(-1j * ph)[None, :, None]


def _angle_peak(snap: np.ndarray, pos: np.ndarray, pitch: float) -> float:
    grid = np.radians(np.arange(-60.0, 60.01, 0.5))
    a = np.exp(-1j * math.pi * pitch * np.outer(np.sin(grid), pos))
    return float(np.degrees(grid[np.argmax(np.abs(a.conj() @ snap))]))


@pytest.mark.parametrize("role", ["down", "front"])
@pytest.mark.parametrize(("rng_m", "vr", "az"), [(1.2, -0.5, 20.0), (2.3, 0.3, -35.0),
                                                 (0.8, 0.0, 0.0)])
def test_point_lands_in_expected_bins(role: str, rng_m: float, vr: float, az: float) -> None:
    radar = PROFILE.radar(role)
    u = np.array([math.sin(math.radians(az)), 0.0, math.cos(math.radians(az))])
    cube = _point(role, rng_m, vr, u)
    loops = cube.shape[0]
    # range: FFT over fast time, peak at 2 S R / c * N / fs
    rspec = np.fft.fft(cube, axis=-1)  # range bins
    k = int(np.argmax(np.abs(rspec).sum(axis=(0, 1))))
    assert abs(k - rng_m / radar.range_resolution_m) <= 0.6
    # doppler: FFT over loops (fftshifted); approaching -> below the centre
    dop = np.abs(np.fft.fftshift(np.fft.fft(rspec[:, :, k], axis=0), axes=0)).sum(axis=1)
    expected = loops // 2 + 2 * vr / radar.wavelength_m * loops * radar.loop_time_us * 1e-6
    assert abs(int(np.argmax(dop)) - expected) <= 0.6
    if vr < 0:
        assert int(np.argmax(dop)) < loops // 2
    # angle along the array columns, after removing the TDM motion phase
    pos = radar.board_spec.virtual_positions(radar.tx_order)
    comp_r = np.fft.fft(_tdm_compensated(cube, role, vr), axis=-1)[:, :, k]
    spec = np.fft.fftshift(np.fft.fft(comp_r, axis=0), axes=0)
    comp = spec[int(np.argmax(dop))]
    row0 = pos[:, 0] == pos[:, 0].min() if role == "down" else np.ones(len(pos), bool)
    pitch = radar.center_freq_ghz / ANTENNAS[radar.board].design_freq_ghz
    est = _angle_peak(comp[row0], pos[row0, 1], pitch)
    assert abs(est - az) <= 1.0


def test_downward_row_axis_angle() -> None:
    """A target toward +Y (array rows) peaks at +theta on the Y column sub-array."""
    u = np.array([0.0, math.sin(math.radians(25.0)), math.cos(math.radians(25.0))])
    cube = _point("down", 1.5, 0.0, u)
    radar = PROFILE.down
    k = round(1.5 / radar.range_resolution_m)
    snap = np.fft.fft(cube, axis=-1)[:, :, k].sum(axis=0)
    pos = radar.board_spec.virtual_positions(radar.tx_order)
    col2 = pos[:, 1] == 2
    pitch = radar.center_freq_ghz / ANTENNAS[radar.board].design_freq_ghz
    assert abs(_angle_peak(snap[col2], pos[col2, 0], pitch) - 25.0) <= 1.0


def test_ods_rx_inversion_in_raw_codes() -> None:
    """The raw codes of RX1/RX2 carry the ODS 180-degree inversion; assembly removes it."""
    radar = PROFILE.down
    u = np.array([0.0, 0.0, 1.0])
    cube = _point("down", 1.0, 0.0, u, noise=0.0)
    stage = AdcStage(radar)
    raw_codes = stage.assembler.to_adc(cube, saturate=False)
    # boresight target: all 4 RX of a slot equal after assembly, RX1/RX2 negated in raw
    ratio = raw_codes[:, 1] / cube[:, 1]
    assert np.allclose(ratio, -1.0, atol=1e-3)
    assert np.allclose(raw_codes[:, 0] / cube[:, 0], 1.0, atol=1e-3)


def test_adc_saturates_and_quantises() -> None:
    radar = PROFILE.down
    stage = AdcStage(radar)
    shape = (radar.loops_per_frame, 12, radar.samples)
    big = np.full(shape, 1e6 + 0.4j, np.complex128)
    quiet = Impairments(noise_counts=0.0)
    dec = decode_frame(stage.encode(big, quiet, np.random.default_rng(0)), radar)
    assert np.all(np.abs(dec.real) >= 32767) and np.all(dec.imag == 0)
    small = np.full(shape, 3.3 + 1.6j, np.complex128)
    cube = CubeAssembler(radar).calibrate(
        decode_frame(stage.encode(small, quiet, np.random.default_rng(0)), radar))
    assert np.all(cube == np.complex64(3 + 2j))


@settings(max_examples=15, deadline=None)
@given(st.floats(0.4, 3.5), st.floats(-1.5, 1.5))
def test_range_and_doppler_property(rng_m: float, vr: float) -> None:
    radar = PROFILE.down
    cube = _point("down", rng_m, vr, np.array([0.0, 0.0, 1.0]), noise=0.0)
    rspec = np.fft.fft(cube, axis=-1)
    k = int(np.argmax(np.abs(rspec).sum(axis=(0, 1))))
    r_mid = rng_m + vr * radar.active_time_ms * 1e-3 / 2  # the target moves during the frame
    assert abs(k - r_mid / radar.range_resolution_m) <= 0.75
    loops = cube.shape[0]
    dop = np.abs(np.fft.fftshift(np.fft.fft(rspec[:, :, k], axis=0), axes=0)).sum(axis=1)
    f = 2 * vr / radar.wavelength_m * loops * radar.loop_time_us * 1e-6
    assert abs(int(np.argmax(dop)) - (loops // 2 + f)) <= 0.75


@pytest.mark.parametrize("role", ["down", "front"])
def test_fast_synthesis_matches_direct_reference(role: str) -> None:
    """Blocked first-order beat expansion vs the sample-by-sample model on a moving floor
    patch (relative error of the whole cube below 0.2 %)."""
    from onboard_agent.sim.radar.fmcw import direct_frame
    from onboard_agent.sim.radar.scenes import make_down_scene

    radar = PROFILE.radar(role)
    mount = motion.MOUNT_DOWN if role == "down" else motion.MOUNT_FRONT
    traj = motion.constant((1.5, -0.6, 0.2), 1.2, 0.2, mount=mount)
    rng = np.random.default_rng(4)
    scene = make_down_scene("carpet", rng, 120)
    synth = FmcwSynth(radar)
    pose = Pose.of(traj, 0.01)
    groups = scene.scatterers(pose)
    fast = synth.frame(traj, 0.0, groups)
    ref = direct_frame(synth, traj, 0.0, groups)
    err = np.linalg.norm(fast - ref) / np.linalg.norm(ref)
    assert err < 0.002
