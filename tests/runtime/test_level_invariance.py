"""The flow and collision estimates do not depend on the absolute signal level (issue #20):
the same simulated frames with every raw I/Q code scaled by -20..+10 dB (rounded and
saturated at the ADC's range) through the flight pipelines and the shipped models. With the
paper's fixed ln-power windows the learned flow's median error grew 2.4x at -20 dB and 12 %
of the collision decisions flipped; the window that follows the noise floor (dsp/level.py)
holds both."""

from __future__ import annotations

import numpy as np
import pytest

from batmobility.cli.evaluate_level import (
    collision_level,
    flow_cases,
    flow_level,
    with_level,
)
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import decode_frame, scale_frame
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars

GAINS = (-20.0, 0.0, 10.0)
CASES = flow_cases(floors={"rough": ("carpet",), "moderate": ("tile",),
                           "smooth": ("polished_floor",)},
                   heights=(0.6, 1.5), speeds=(0.3,), directions=(0.0, 135.0))


@pytest.fixture(scope="module")
def flow_noise():
    return flow_level(load_profile("40hz"), CASES, GAINS, frames=6, progress=False)


@pytest.mark.parametrize("source", ["gated", "learned"])
@pytest.mark.parametrize("gain", [-20.0, 10.0])
def test_flow_error_does_not_depend_on_the_level(flow_noise, source: str, gain: float) -> None:
    at0 = flow_noise.median(0.0, source)
    assert abs(flow_noise.median(gain, source) / at0 - 1.0) <= 0.10, (source, gain, at0)


def test_the_fixed_window_does_depend_on_it() -> None:
    """The check above can fail: with the paper's window the learned flow moves."""
    prof = with_level(load_profile("40hz"), "fixed")
    res = flow_level(prof, CASES, (-20.0, 0.0), frames=4, progress=False)
    assert res.median(-20.0, "learned") > 1.3 * res.median(0.0, "learned")


@pytest.mark.parametrize(("level", "ok"), [("noise", True), ("fixed", False)])
def test_collision_decisions_do_not_depend_on_the_level(level: str, ok: bool) -> None:
    """8 test scenes, 32 frames, 96 sector decisions per gain. Noise floor: 3 / 1 / 0 of 96
    differ from 0 dB at -20 / -14 / +10 dB (at -20 dB the simulated units' 0.4-1.4 codes of
    noise meet the ADC's 0.29 codes of rounding); the fixed window: 21 / 10 / 1."""
    prof = with_level(load_profile("40hz"), "noise" if ok else "fixed")
    res = collision_level(prof, jobs=8, gains_db=(-20.0, -14.0, 0.0, 10.0), progress=False)
    assert res.decisions[0.0].shape == (32, 3)
    assert res.accuracy(0.0) > 0.75
    pooled = float(np.mean([res.changed(g) for g in (-20.0, -14.0, 10.0)]))
    assert (pooled <= 0.02 and max(res.changed(g) for g in (-20.0, -14.0, 10.0)) <= 0.04) == ok


def test_scale_frame_scales_and_saturates_like_the_adc() -> None:
    prof = load_profile("40hz")
    world = ClosedLoopRadars(prof, "carpet", "open", seed=2, budget_ms=0.0)
    raw, _ = world.step(TrueState(0.0, (0.0, 0.0, -0.4), (0.0, 0.0, 0.0), 0, 0, 0, 0, True))
    cube = decode_frame(raw, prof.down)
    up = decode_frame(scale_frame(raw, prof.down, 20.0), prof.down)
    np.testing.assert_array_equal(decode_frame(scale_frame(raw, prof.down, 0.0), prof.down), cube)
    inside = np.abs(cube.real) * 10 < 32000
    np.testing.assert_allclose(up.real[inside], np.rint(cube.real[inside] * 10), atol=1)
    assert up.real.max() <= 32767 and up.real.min() >= -32768
    down = decode_frame(scale_frame(raw, prof.down, -20.0), prof.down)
    np.testing.assert_allclose(down.imag, np.rint(cube.imag / 10), atol=1)


def test_level_scores_the_models_it_is_given(tmp_path) -> None:
    """``evaluate level --models DIR`` scores DIR's collision model: a copy of the shipped
    one decides alike, a folder without one is refused by name."""
    import shutil

    from onboard_agent.errors import UserError
    from onboard_agent.inference import COLLISION_MODEL

    prof = load_profile("40hz")
    shutil.copy(COLLISION_MODEL, tmp_path / "collision.onnx")
    shipped = collision_level(prof, jobs=1, gains_db=(0.0,), progress=False)
    copied = collision_level(prof, jobs=1, gains_db=(0.0,), progress=False, models=tmp_path)
    np.testing.assert_array_equal(copied.decisions[0.0], shipped.decisions[0.0])
    with pytest.raises(UserError, match="collision"):
        collision_level(prof, jobs=1, gains_db=(0.0,), progress=False,
                        models=tmp_path / "empty")
