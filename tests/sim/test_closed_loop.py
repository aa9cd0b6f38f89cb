"""The closed-loop hook: true vehicle states in, decodable frames of both radars out, whose
heatmaps follow the vehicle's motion."""

from __future__ import annotations

import numpy as np
import pytest

from onboard_agent.dsp.capon import CaponProcessor
from onboard_agent.dsp.ego_motion import EgoMotionConfig, EgoMotionEstimator
from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars, Interpolated, RadarRenderer
from onboard_agent.sim.radar.motion import MOUNT_DOWN, ypr_matrix
from onboard_agent.sim.radar.scenes import make_down_scene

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


def _state(t: float, a: float, v0: float, yaw: float = 0.0, yaw_rate: float = 0.0) -> TrueState:
    """Level flight north from the origin at 1 m height, accelerating at ``a`` (m/s^2)."""
    return TrueState(t, (v0 * t + 0.5 * a * t * t, 0.0, -1.0), (v0 + a * t, 0.0, 0.0), 0.0,
                     0.0, yaw + yaw_rate * t, yaw_rate, True)


def test_interpolated_motion_is_exact_for_a_constant_acceleration() -> None:
    start, end = _state(0.3, 2.0, 0.2, yaw=3.1, yaw_rate=1.0), _state(0.366, 2.0, 0.2,
                                                                        yaw=3.1, yaw_rate=1.0)
    traj = Interpolated(start, end, MOUNT_DOWN)
    t = np.linspace(0.3, 0.366, 7)
    want = np.array([_state(x, 2.0, 0.2).position for x in t])
    assert np.allclose(traj.position(t), want, atol=1e-12)
    assert np.allclose(traj.velocity(t)[:, 0], 0.2 + 2.0 * t, atol=1e-12)
    # the yaw crosses +-pi between the two states: the short way round
    mid = traj.rotation(np.array([0.333]))[0] @ MOUNT_DOWN.T
    assert np.allclose(mid, ypr_matrix(np.array([3.1 + 0.333]), np.zeros(1),
                                       np.zeros(1))[0], atol=1e-9)


def test_a_frame_rendered_between_two_states_reads_the_motion_over_its_chirps() -> None:
    """Regression (2026-12-25): every frame was extrapolated from the state at its start, so
    a 15 Hz frame (66 ms of chirps) of an accelerating vehicle read the velocity at its start;
    given its end state it reads the mean over its chirps, as a real radar does."""
    prof = load_profile("15hz")
    radar = prof.down
    est = EgoMotionEstimator(radar, EgoMotionConfig())
    asm = CubeAssembler(radar)
    active = radar.active_time_ms * 1e-3
    a, v0 = 2.0, 0.2
    ends, starts = [], []  # reading minus the mean velocity over the chirps, m/s
    for seed in range(3):
        rng = np.random.default_rng(seed)
        scene = make_down_scene("carpet", rng, 400, center=(0.0, 0.0))
        renderer = RadarRenderer(radar, "down", scene, rng)
        for k in range(3):
            t = 0.2 * k
            start, end = _state(t, a, v0), _state(t + active, a, v0)
            mean_v = v0 + a * (t + active / 2)
            for out, raw in ((ends, renderer.render(start, end)),
                             (starts, renderer.render(start))):
                e = est.estimate(asm.frame_bytes(raw, k).cube, 1.0)
                assert e.valid
                out.append(e.vx - mean_v)
    half = a * active / 2  # 66 mm/s: what the start's velocity misses of the mean
    assert abs(float(np.median(ends))) < 0.015
    assert float(np.median(starts)) == pytest.approx(-half, abs=0.015)
