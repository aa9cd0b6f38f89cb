"""The altimeter measures the vertical distance to the floor, not the slant range of a rough
floor's oblique return (PX4 SITL saw the radar read 5 % long over carpet)."""

from __future__ import annotations

import numpy as np
import pytest

from onboard_agent.dsp import FlowProcessor
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars


def _altitudes(floor: str, h: float, seed: int, frames: int = 24) -> np.ndarray:
    prof = load_profile("40hz")
    # a fixed scatterer count: the default adapts it to the render time, which made the
    # result depend on the machine's speed (CI read +3.3 cm over carpet at 2 m)
    world = ClosedLoopRadars(prof, floor, "open", seed=seed, budget_ms=0.0,
                             min_points=400, max_points=400)
    asm = CubeAssembler(prof.down)
    dsp = FlowProcessor(prof)
    period = prof.down.frame_period_ms / 1000
    out = []
    for k in range(frames):
        t = k * period
        state = TrueState(t, (0.3 * t, 0.0, -h), (0.3, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, True)
        down, _ = world.step(state)
        alt = dsp.update_frame(asm.frame_bytes(down, k)).altitude
        if alt.valid:
            out.append(alt.altitude_m)
    return np.asarray(out)


@pytest.mark.parametrize(("floor", "h"), [("carpet", 1.0), ("carpet", 2.0), ("asphalt", 1.5),
                                          ("polished_floor", 1.0), ("carpet", 0.6)])
def test_altitude_is_the_vertical_distance(floor: str, h: float) -> None:
    alt = np.concatenate([_altitudes(floor, h, seed) for seed in range(3)])
    assert alt.size >= 60
    assert abs(float(np.median(alt)) - h) < 0.02  # the peak read +4 / +5 cm over carpet
