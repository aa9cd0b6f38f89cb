"""The demo's radars are units: a profile switch sends a board another cfg, it does not swap
the board (its noise, channel, receiver and antenna errors stay)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from batmobility.demo import ClosedLoopWorld
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.adc import AdcStage, reconfigured, sample_impairments


def _world(seed: int = 0) -> ClosedLoopWorld:
    return ClosedLoopWorld(lambda: TrueState(), "carpet", seed, budget_ms=0.0)


def test_a_switch_keeps_the_unit_and_the_first_draw_is_unchanged() -> None:
    """15 Hz, then 40 Hz, then 15 Hz again on the downward radar: one unit. Its errors are
    the ones a renderer drew for itself before (so flights without a switch are the same
    flights), the forward radar is another unit, and each renderer keeps its own noise
    stream."""
    world = _world()
    down15, down40 = load_profile("15hz").down, load_profile("40hz").down
    first = world.renderer("down", down15)
    again = [world.renderer("down", down40), world.renderer("down", down15)]
    for r in again:
        assert r.imp.noise_counts == first.imp.noise_counts
        assert r.imp.gain_db == first.imp.gain_db
        assert r.imp.channel_error is not None and first.imp.channel_error is not None
        np.testing.assert_array_equal(r.imp.channel_error, first.imp.channel_error)
        assert r.rng is not first.rng
    seeds = np.random.SeedSequence(0)
    seeds.spawn(1)  # the scene's
    drawn = sample_impairments(np.random.default_rng(seeds.spawn(1)[0]), down15)
    assert first.imp.noise_counts == drawn.noise_counts
    front = world.renderer("front", load_profile("40hz").front)
    assert front.imp.noise_counts != first.imp.noise_counts


def test_a_reconfigured_unit_keeps_its_offset_from_the_cfgs_range_bias() -> None:
    radar = load_profile("40hz").down
    unit = sample_impairments(np.random.default_rng(1), radar)
    moved = radar.model_copy(update={"range_bias_m": 0.03})
    got = reconfigured(unit, radar, moved)
    assert got.range_bias_m == pytest.approx(0.03 + unit.range_bias_m - radar.range_bias_m)
    assert got.noise_counts == unit.noise_counts
    assert reconfigured(unit, radar, radar) is unit
    with pytest.raises(ValueError, match="virtual channels"):
        reconfigured(replace(unit), radar, load_profile("40hz").front)


def test_a_new_phase_compensation_leaves_the_boards_raw_response() -> None:
    """A cfg with another compRangeBiasAndRxChanPhase (a recalibration sent live): the same
    physical cube comes out of the ADC as the same raw values, the board's channels being
    its own; the residual after compensation is what moves."""
    radar = load_profile("40hz").down
    unit = sample_impairments(np.random.default_rng(2), radar)
    comp = list(radar.rx_phase_comp)
    comp[2:4] = [0.0, 1.0]  # (TX0, RX1) rotated by 90 degrees
    moved = radar.model_copy(update={"rx_phase_comp": tuple(comp)})
    got = reconfigured(unit, radar, moved)
    assert got.channel_error is not None and unit.channel_error is not None
    cube = np.random.default_rng(3).standard_normal(
        (radar.loops_per_frame, radar.num_virtual, radar.samples)).astype(np.complex64)
    before = AdcStage(radar).assembler.to_adc(cube * unit.channel_error[None, :, None],
                                              saturate=False)
    after = AdcStage(moved).assembler.to_adc(cube * got.channel_error[None, :, None],
                                             saturate=False)
    np.testing.assert_allclose(after, before, rtol=1e-4, atol=1e-3)
    assert not np.allclose(got.channel_error, unit.channel_error)
