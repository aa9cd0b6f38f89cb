"""Cube assembly: board sign flips, calibration through the chirp order, azimuth flip, timing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.errors import ConfigError
from onboard_agent.radar.boards import load_board
from onboard_agent.radar.cube import (
    CubeAssembler,
    azimuth_permutation,
    channel_gains,
    frame_end_time_s,
)
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import cube_shape, decode_frame, encode_frame

DOWN = load_profile("30hz").down
FRONT = load_profile("30hz").front


def rand_cube(radar, seed=0, scale=1000.0):
    rng = np.random.default_rng(seed)
    shape = cube_shape(radar)
    return (rng.normal(0, scale, shape) + 1j * rng.normal(0, scale, shape)).astype(np.complex64)


def test_ods_flips_rx1_rx2_only() -> None:
    asm = CubeAssembler(DOWN)
    adc = np.ones(cube_shape(DOWN), np.complex64)
    cube = asm.calibrate(adc)
    expect = np.array([1, -1, -1, 1] * 3, np.float32)
    assert np.array_equal(cube[0, :, 0].real, expect)


def test_calibration_maps_through_chirp_order() -> None:
    # chirp order TX0, TX2, TX1 (masks 1, 4, 2): slot 1 must use TX2's coefficients (4.3)
    comp = [1.0, 0.0] * 12
    for rx in range(4):
        comp[2 * (2 * 4 + rx)] = 0.0  # TX2 coefficient = j
        comp[2 * (2 * 4 + rx) + 1] = 1.0
        comp[2 * (1 * 4 + rx)] = 2.0  # TX1 coefficient = 2
    radar = FRONT.model_copy(update={"tx_order": [1, 4, 2], "rx_phase_comp": tuple(comp)})
    g = channel_gains(radar, radar.board_spec)
    assert np.allclose(g[0:4], 1)
    assert np.allclose(g[4:8], 1j)
    assert np.allclose(g[8:12], 2)


def test_rx_mask_subset_uses_physical_rx() -> None:
    comp = [float(i) for i in range(24)]
    radar = DOWN.model_copy(update={"rx_mask": 0b1010, "rx_phase_comp": tuple(comp)})
    g = channel_gains(radar, radar.board_spec)
    assert g.shape == (6,)
    # slot 0 = TX0, rx 1 -> pair 1 = (2, 3) with the ODS flip of RX1 -> -(2 + 3j)
    assert g[0] == -(2 + 3j)
    # slot 2 = TX2, rx 3 -> pair 11 = (22, 23), no flip
    assert g[5] == 22 + 23j


def test_azimuth_flip_mirrors_columns() -> None:
    board = load_board("iwr1843boost").model_copy(update={"azimuth_flip": True})
    perm = azimuth_permutation(FRONT, board)
    assert perm is not None
    assert list(perm) == [7, 6, 5, 4, 3, 2, 1, 0]
    elevated = FRONT.model_copy(update={"tx_order": [1, 4, 2]})
    perm3 = azimuth_permutation(elevated, board)
    assert perm3 is not None
    assert list(perm3[8:]) == [11, 10, 9, 8]
    assert azimuth_permutation(FRONT, load_board("iwr1843boost")) is None
    with pytest.raises(ConfigError, match="mirror"):
        azimuth_permutation(FRONT.model_copy(update={"rx_mask": 0b1011, "tx_order": [1]}), board)


@pytest.mark.parametrize("radar", [DOWN, FRONT], ids=["down", "front"])
def test_physical_to_adc_round_trip(radar) -> None:
    comp = tuple(np.random.default_rng(3).uniform(0.5, 1.0, 24))
    radar = radar.model_copy(update={"rx_phase_comp": comp})
    asm = CubeAssembler(radar)
    truth = rand_cube(radar)
    adc = asm.to_adc(truth)
    assert np.array_equal(decode_frame(encode_frame(adc, radar), radar), adc)
    frame = asm.frame_bytes(encode_frame(adc, radar), index=3)
    # only ADC rounding separates the assembled cube from the truth
    gain = np.abs(channel_gains(radar, radar.board_spec))[None, :, None]
    err = np.abs(frame.cube - truth) / gain
    assert err.max() <= 0.5 * np.sqrt(2) + 1e-4
    assert err.max() > 0.3  # the ADC really rounds
    assert frame.index == 3 and frame.complete and not frame.has_gaps


def test_to_adc_saturates_and_rejects_zero_coefficient() -> None:
    asm = CubeAssembler(DOWN)
    big = np.full(cube_shape(DOWN), 1e9 + 1e9j, np.complex64)
    adc = asm.to_adc(big)
    assert adc.real.max() == 32767 and adc.real.min() == -32768
    zero = DOWN.model_copy(update={"rx_phase_comp": (0.0, 0.0) + (1.0, 0.0) * 11})
    with pytest.raises(ConfigError, match="coefficient"):
        CubeAssembler(zero).to_adc(big)


def test_frame_end_time() -> None:
    # architecture.md 4.3: frame k ends at k * period + loops * loop time
    t = frame_end_time_s(DOWN, 5)
    assert t == pytest.approx(5 * DOWN.frame_period_ms / 1e3
                              + DOWN.loops_per_frame * DOWN.loop_time_us / 1e6)
    assert frame_end_time_s(DOWN, 0) < DOWN.frame_period_ms / 1e3


@settings(max_examples=40, deadline=None)
@given(
    fmt=st.sampled_from(["complex1x", "complex2x"]),
    swap=st.booleans(),
    bits=st.sampled_from([12, 14, 16]),
    flip=st.booleans(),
    seed=st.integers(0, 2**31),
)
def test_compiled_assembly_is_decode_then_calibrate(
    fmt: str, swap: bool, bits: int, flip: bool, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    for base, board_flip in ((DOWN, False), (FRONT, flip)):
        for comp in (base.rx_phase_comp, tuple(float(x) for x in rng.normal(0, 1, 24))):
            radar = base.model_copy(update={"adc_format": fmt, "iq_swap": swap,
                                            "adc_bits": bits, "loops_per_frame": 3,
                                            "rx_phase_comp": comp})
            board = radar.board_spec.model_copy(update={"azimuth_flip": board_flip})
            asm = CubeAssembler(radar, board)
            # every 16-bit word, including upper bits a 12/14-bit stream leaves set
            words = rng.integers(-32768, 32768, radar.bytes_per_frame // 2).astype(np.int16)
            raw = words.tobytes()
            fast = asm.frame_bytes(raw, 0).cube
            slow = asm.calibrate(decode_frame(raw, radar))
            assert fast.dtype == np.complex64
            if comp == base.rx_phase_comp:  # the boards' factors (+-1): bit for bit
                assert np.array_equal(fast, slow)
            else:  # arbitrary factors: numpy's complex product may round differently
                scale = float(np.abs(slow).max())
                np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-6 * scale)
