"""The velocity the agent sends is the frame's Doppler ego-motion where it is valid.

PX4 SITL and the built-in vehicle both saw PX4's position estimate run 9-12 % long: the
learned 40 Hz model read 0.30 m/s as 0.32-0.34 m/s (a non-linear speed response) and PX4
integrated it. With ``flow.velocity = "gated"`` the physics estimate replaces it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard_agent.inference import flow_model
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.runtime.pipeline import DownwardPipeline
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars


def _updates(velocity: str, v: tuple[float, float], h: float, floor: str, seed: int):
    prof = load_profile("40hz").with_velocity(velocity)
    pipe = DownwardPipeline(prof, flow_model(prof))
    world = ClosedLoopRadars(prof, floor, "open", seed=seed, budget_ms=0.0)  # machine-independent
    asm = CubeAssembler(prof.down)
    period = prof.down.frame_period_ms / 1000
    out = []
    for k in range(30):
        t = k * period
        state = TrueState(t, (v[0] * t, v[1] * t, -h), (v[0], v[1], 0.0), 0.0, 0.0, 0.0, 0.0,
                          True)
        down, _ = world.step(state)
        u = pipe.process(asm.frame_bytes(down, k))
        if k >= 10 and u.quality > 0:
            out.append(u)
    return out


@pytest.mark.parametrize(("v", "h", "floor"), [((0.3, 0.0), 1.0, "carpet"),
                                               ((0.0, 0.3), 0.6, "carpet"),
                                               ((0.2, -0.2), 1.5, "tile")])
def test_the_velocity_sent_has_no_scale_error(v: tuple[float, float], h: float,
                                              floor: str) -> None:
    ups = _updates("gated", v, h, floor, seed=1)
    assert len(ups) >= 15
    assert {u.source for u in ups} == {"ego-motion"}
    est = np.median([[u.vx, u.vy] for u in ups], axis=0)
    speed = math.hypot(*v)
    scale = float(np.dot(est, v)) / speed**2
    # seeds 0-4: 1.006-1.019 over carpet, 0.966-1.030 over tile at 1.5 m; the learned model
    # alone: 1.12 at 0.3 m/s, 1 m, carpet
    assert abs(scale - 1.0) < 0.04
    assert float(np.linalg.norm(est - np.asarray(v))) < 0.02
    assert all(u.flow_x == pytest.approx(u.vx / u.altitude) for u in ups)


def test_learned_stays_available_for_comparison() -> None:
    ups = _updates("learned", (0.3, 0.0), 1.0, "carpet", seed=1)
    assert ups and {u.source for u in ups} == {"model"}
