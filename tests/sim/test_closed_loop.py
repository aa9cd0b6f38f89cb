"""The closed-loop hook: true vehicle states in, decodable frames of both radars out, whose
heatmaps follow the vehicle's motion."""

from __future__ import annotations

import numpy as np

from onboard_agent.dsp.capon import CaponProcessor
from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars

PROFILE = load_profile("40hz")


def _run(velocity: tuple[float, float, float], frames: int = 4) -> tuple[np.ndarray, bool]:
    loop = ClosedLoopRadars(PROFILE, "carpet", "wall", seed=3, budget_ms=1000.0,
                            max_points=800)
    down_asm, front_asm = CubeAssembler(PROFILE.down), CubeAssembler(PROFILE.front)
    flow, capon = FlowProcessor(PROFILE), CaponProcessor(PROFILE)
    period = PROFILE.frame_period_ms * 1e-3
    heat, front_ok = None, True
    for k in range(frames):
        t = k * period
        pos = (velocity[0] * t, velocity[1] * t, -1.0)
        state = TrueState(t, pos, velocity, 0.0, 0.0, 0.0, 0.0, True)
        down, front = loop.step(state)
        assert len(down) == PROFILE.down.bytes_per_frame
        assert len(front) == PROFILE.front.bytes_per_frame
        heat = flow.update(down_asm.frame_bytes(down, k).cube).heatmap
        front_ok &= capon.update(front_asm.frame_bytes(front, k).cube).valid
    assert heat is not None
    return heat, front_ok


def test_closed_loop_follows_the_vehicle() -> None:
    rows = np.arange(24) - 11.5
    cols = np.sin(np.radians(np.linspace(-60, 60, 24)))

    def slope(h: np.ndarray) -> float:
        w = h - h.min()
        return float((w * rows[:, None] * cols[None, :]).sum() / w.sum())

    fwd, ok = _run((0.8, 0.0, 0.0))
    back, _ = _run((-0.8, 0.0, 0.0))
    assert ok
    assert slope(fwd[0]) < -0.2 < 0.2 < slope(back[0])


def test_adaptation_reduces_points_under_a_tight_budget() -> None:
    loop = ClosedLoopRadars(PROFILE, budget_ms=0.5, min_points=100, max_points=2000)
    start = loop.points
    for k in range(6):
        t = k * 0.025
        loop.step(TrueState(t, (0.2 * t, 0.0, -1.0), (0.2, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, True))
    assert loop.points < start
    assert loop.points >= 100


def test_a_radar_resting_on_the_floor_renders_every_surface() -> None:
    """On the ground the specular point (a smooth floor's glint) sits at the antenna itself:
    its direction was 0/0, so a polished floor made the synthesis raise 'cannot convert float
    NaN to integer' before take-off."""
    from onboard_agent.sim.radar.materials import SURFACES

    state = TrueState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, True)
    for surface in SURFACES:
        loop = ClosedLoopRadars(PROFILE, surface, "open", seed=1, budget_ms=0.0)
        with np.errstate(invalid="raise", divide="raise"):
            down, _ = loop.step(state)
        assert len(down) == PROFILE.down.bytes_per_frame, surface
