"""Altitude: within one range bin over 0.3-4 m, clutter removal, validity, fast == reference."""

from __future__ import annotations

import numpy as np
import pytest
from dsp_synth import Scatterer, frame_cube
from helpers import profile
from hypothesis import example, given, settings
from hypothesis import strategies as st

from onboard_agent.dsp import AltitudeLimits, FlowProcessor
from onboard_agent.dsp.altitude import AltitudeSearch
from onboard_agent.dsp.reference import altitude_power_profile


def floor_patch(h: float, v: float, seed: int = 0) -> list[Scatterer]:
    """A small patch of floor under the radar (within ~8 deg of nadir), moving at v."""
    rng = np.random.default_rng(seed)
    out = [Scatterer((0.0, 0.0, h), (v, 0.3 * v, 0.0), 60.0, 0.0)]
    for _ in range(6):
        x, y = rng.uniform(-0.14, 0.14, 2) * h
        out.append(Scatterer((x, y, h), (v, 0.3 * v, 0.0), 20.0, float(rng.uniform(0, 6.3))))
    return out


@settings(max_examples=25, deadline=None)
@given(h=st.floats(0.3, 4.0), seed=st.integers(0, 1000))
def test_altitude_within_one_range_bin(h: float, seed: int) -> None:
    p = profile("40hz")
    proc = FlowProcessor(p)
    rng = np.random.default_rng(seed)
    cube = frame_cube(p.down, floor_patch(h, 0.5, seed), 0, noise_std=3.0, rng=rng)
    alt = proc.update(cube).altitude
    assert alt.valid, alt.reason
    assert abs(alt.altitude_m - h) <= p.down.range_resolution_m
    assert 0.0 < alt.confidence <= 1.0 and alt.snr_db > 8.0
    search = AltitudeSearch(p.down, AltitudeLimits())
    ref = search.estimate(altitude_power_profile(cube, search.bins_needed))
    assert ref.altitude_m == pytest.approx(alt.altitude_m, abs=1e-4)


def test_hovering_still_sees_the_floor_through_strong_leakage() -> None:
    """A still radar over a still floor keeps its altitude; leakage and airframe returns
    close to the radar (much stronger than the floor) do not capture the peak."""
    p = profile("40hz")
    leakage = [Scatterer((0.0, 0.0, 0.03), (0.0, 0.0, 0.0), 3000.0, 0.0),
               Scatterer((0.05, 0.0, 0.08), (0.0, 0.0, 0.0), 800.0, 1.0)]
    cube = frame_cube(p.down, floor_patch(1.5, 0.0) + leakage, 0, noise_std=3.0)
    alt = FlowProcessor(p).update(cube).altitude
    assert alt.valid, alt.reason
    assert abs(alt.altitude_m - 1.5) <= p.down.range_resolution_m


def test_limits_and_range_bias() -> None:
    p = profile("30hz")
    cube = frame_cube(p.down, floor_patch(2.0, 0.5), 0, noise_std=3.0)
    low_max = FlowProcessor(p, AltitudeLimits(max_altitude_m=1.0)).update(cube).altitude
    assert not low_max.valid  # the floor at 2 m is outside the search window
    biased = p.model_copy(update={"down": p.down.model_copy(update={"range_bias_m": 0.1})})
    alt = FlowProcessor(biased).update(cube).altitude
    base = FlowProcessor(p).update(cube).altitude
    assert alt.valid and base.valid
    assert alt.altitude_m == pytest.approx(base.altitude_m - 0.1, abs=1e-6)  # SDK: minus bias
    high_min = FlowProcessor(p, AltitudeLimits(min_altitude_m=2.5)).update(cube).altitude
    assert not high_min.valid


def test_limits_without_any_bin_are_an_error() -> None:
    with pytest.raises(ValueError, match="contain no range bin"):
        AltitudeSearch(
            profile("40hz").down, AltitudeLimits(min_altitude_m=3.0, max_altitude_m=3.01)
        )


def _leak(r1: float, a1: float, r2: float, a2: float, phase: float) -> list[Scatterer]:
    """A static TX-to-RX leak and a weaker radome / airframe return, both below 0.2 m."""
    return [Scatterer((0.0, 0.0, r1), (0.0, 0.0, 0.0), a1, 0.0),
            Scatterer((0.01, 0.0, r2), (0.0, 0.0, 0.0), a2, phase)]


@settings(max_examples=30, deadline=None)
@given(r1=st.floats(0.005, 0.15), a1=st.floats(300.0, 30000.0), r2=st.floats(0.005, 0.15),
       rel=st.floats(0.0, 0.5), phase=st.floats(0.0, 6.28), dc=st.floats(0.0, 2000.0))
# found by hypothesis in a full run: the three static returns null bin 2, and bin 3 (0.234 m)
# became a peak above the per-bin sidelobe mask (read 0.22 m, valid, 70 dB)
@example(r1=0.0543, a1=4445.0, r2=0.1469, rel=0.357, phase=2.37, dc=1548.0)
def test_leak_only_cube_gives_no_valid_altitude(r1: float, a1: float, r2: float, rel: float,
                                                phase: float, dc: float) -> None:
    """Regression (issue 22): with a strong leak and no floor return the altimeter reported
    0.234 m, valid, at 35 dB SNR -- the Hann sidelobe of the leak at the window's edge."""
    p = profile("40hz")
    cube = frame_cube(p.down, _leak(r1, a1, r2, rel * a1, phase), 0, noise_std=3.0)
    cube += np.complex64(dc * np.exp(1j * phase))  # ADC DC offset
    alt = FlowProcessor(p).update(cube).altitude
    assert not alt.valid, (alt.altitude_m, alt.snr_db)
    search = AltitudeSearch(p.down, AltitudeLimits())
    assert not search.estimate(altitude_power_profile(cube, search.bins_needed)).valid


@pytest.mark.parametrize("h", [0.45, 0.8, 1.5, 3.0])
@pytest.mark.parametrize("leak", [(0.03, 3000.0, 0.09, 800.0), (0.12, 10000.0, 0.05, 2000.0)])
def test_floor_plus_leak_gives_the_floor(h: float, leak: tuple[float, float, float, float]
                                         ) -> None:
    p = profile("40hz")
    cube = frame_cube(p.down, floor_patch(h, 0.0) + _leak(*leak, 1.0), 0, noise_std=3.0)
    cube += np.complex64(500.0)
    alt = FlowProcessor(p).update(cube).altitude
    assert alt.valid, alt.reason
    assert abs(alt.altitude_m - h) <= p.down.range_resolution_m
    assert alt.snr_db > 8.0
