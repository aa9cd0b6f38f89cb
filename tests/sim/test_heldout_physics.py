"""The held-out physics of ``batmobility evaluate held-out`` really differ from training: a
tilted floor, stronger channel residuals, more clutter (issue #20)."""

from __future__ import annotations

import math

import numpy as np

from batmobility.cli.evaluate_heldout import CONDITIONS, HeldOutResult, evaluate_held_out
from onboard_agent.dsp import FlowProcessor
from onboard_agent.dsp.ego_motion import EgoMotionEstimator
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.adc import sample_impairments
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars
from onboard_agent.sim.radar.scenes import make_down_scene


def test_a_tilted_floor_is_nearer_and_still_gives_the_velocity() -> None:
    """Over a floor tilted 20 deg the nearest surface is h cos(20 deg) away (1.41 m at 1.5 m),
    and the floor's points are still static: the Doppler ego-motion gives the velocity."""
    prof = load_profile("40hz")
    rng = np.random.default_rng(4)
    scene = make_down_scene("carpet", rng, 400)
    scene.tilt_rad, scene.tilt_azimuth_rad = math.radians(20.0), math.radians(30.0)
    normal = scene.plane.normal
    assert abs(abs(normal[2]) - math.cos(math.radians(20.0))) < 1e-9
    world = ClosedLoopRadars(prof, "carpet", "open", seed=4, budget_ms=0.0, down_scene=scene)
    asm, dsp, ego = CubeAssembler(prof.down), FlowProcessor(prof), EgoMotionEstimator(prof.down)
    period = prof.down.frame_period_ms / 1000
    alts, errs = [], []
    for k in range(10):
        t = k * period
        state = TrueState(t, (0.0, 0.3 * t, -1.5), (0.0, 0.3, 0.0), 0.0, 0.0, 0.0, 0.0, True)
        frame = asm.frame_bytes(world.step(state)[0], k)
        alt = dsp.update_frame(frame).altitude
        alts.append(alt.altitude_m)
        e = ego.estimate_frame(frame, alt.altitude_m)
        errs.append(math.hypot(e.vx, e.vy - 0.3))
    assert abs(np.median(alts) - 1.5 * math.cos(math.radians(20.0))) < 0.03, np.median(alts)
    assert np.median(errs) < 0.02, errs


def test_the_conditions_change_the_physics() -> None:
    radar = load_profile("40hz").down
    spread = [np.std(np.angle(sample_impairments(np.random.default_rng(s), radar, sev)
                              .channel_error)) for sev in (1.0, 3.0) for s in range(20)]
    assert np.mean(spread[20:]) > 2.5 * np.mean(spread[:20])
    assert CONDITIONS["low"].heights_m == (0.3,)
    busy = make_down_scene("tile", np.random.default_rng(0), 400, clutter_objects=20)
    assert len(busy.clutter) == 20


def test_evaluate_held_out_scores_every_estimate() -> None:
    res = evaluate_held_out("40hz", ["nominal", "tilted"], frames=2, seeds=1, progress=False)
    assert isinstance(res, HeldOutResult)
    for cond in ("nominal", "tilted"):
        for est in ("gated", "fused", "learned", "ego"):
            assert 0.0 <= res.median(cond, est) < 0.3, (cond, est)
    hi, _lo, n_hi, _n_lo = res.by_quality(["tilted"])
    assert n_hi > 0 and hi < 0.05
