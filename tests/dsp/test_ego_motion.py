"""Doppler ego-motion (onboard_agent.dsp.ego_motion) against the simulator and physics.

Frames come from the project's byte-exact simulator (ClosedLoopRadars -> raw bytes ->
CubeAssembler) at known velocities, heights and floors; the physics check renders point
scatterers at known directions with the simulator's FMCW synthesiser (FmcwSynth), which
models every chirp's own time (TDM slot offsets included).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard_agent.dsp.altitude import AltitudeEstimator, AltitudeLimits
from onboard_agent.dsp.ego_kernels import lag_pairs
from onboard_agent.dsp.ego_motion import EgoMotionConfig, EgoMotionEstimator
from onboard_agent.radar.cube import CubeAssembler, RadarFrame
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars
from onboard_agent.sim.radar.fmcw import FmcwSynth, Scatterers
from onboard_agent.sim.radar.scenes import body_scatterers

PROFILE = load_profile("40hz")
RADAR = PROFILE.down
# the simulator's ODS antenna is designed at 62 GHz (sim.fmcw.ANTENNAS): pitch at the carrier
SIM_PITCH = RADAR.center_freq_ghz / 62.0


def estimator(pitch: float = SIM_PITCH, refine: int = 4) -> EgoMotionEstimator:
    return EgoMotionEstimator(RADAR, EgoMotionConfig(pitch_half_wavelengths=pitch,
                                                     refine_iterations=refine))


def simulated_cubes(floor: str, v: tuple[float, float], h: float, seed: int,
                    frames: int) -> list[np.ndarray]:
    """Frames of the downward radar flying level at ``v`` (m/s, NED = array frame) at
    height ``h`` (m) over ``floor``, decoded from the simulator's raw bytes."""
    # budget 0: a fixed floor density (400 points), not scaled to this machine's render time
    world = ClosedLoopRadars(PROFILE, floor, "open", seed=seed, budget_ms=0.0)
    asm = CubeAssembler(RADAR)
    period = RADAR.frame_period_ms / 1000
    out = []
    for k in range(frames):
        t = k * period
        state = TrueState(t, (v[0] * t, v[1] * t, -h), (v[0], v[1], 0.0), 0.0, 0.0, 0.0,
                          0.0, True)
        down, _ = world.step(state)
        out.append(asm.frame_bytes(down, k).cube)
    return out


# (vx, vy) m/s, height m: both axes, both signs, diagonals, 0.1-0.8 m/s, 0.4-2.5 m
CASES = [((0.1, 0.0), 0.4), ((0.0, -0.8), 2.5), ((0.3, -0.3), 1.0), ((-0.5, 0.25), 1.6),
         ((0.0, 0.15), 0.7)]


@pytest.mark.parametrize("floor", ["carpet", "tile", "polished_floor"])
def test_simulated_floor_velocity(floor: str) -> None:
    est = estimator()
    errors, scales = [], []
    invalid = 0
    for i, (v, h) in enumerate(CASES):
        res = [est.estimate(c, h) for c in simulated_cubes(floor, v, h, 10 + i, 3)]
        invalid += sum(not r.valid for r in res)
        speed = math.hypot(*v)
        for r in (r for r in res if r.valid):
            errors.append(math.hypot(r.vx - v[0], r.vy - v[1]))
            # a frame far off must say so (polished floor at 2.5 m: 9 cm/s at confidence 0.28)
            assert errors[-1] < 0.05 or r.confidence < 0.35, (v, h, errors[-1], r.confidence)
            scales.append((r.vx * v[0] + r.vy * v[1]) / speed**2)
            assert r.inliers >= 10 and 0.0 < r.confidence <= 1.0
    assert invalid <= 2, invalid  # the smooth floor at 2.5 m has few oblique returns
    assert np.median(errors) < 0.02, errors
    assert np.max(errors) < 0.1, errors
    assert abs(np.median(scales) - 1.0) < 0.04, scales


def test_moving_toward_plus_x_reads_positive_vx() -> None:
    """The sign convention of architecture.md 4.1, through the whole hardware path."""
    for v in ((0.4, 0.0), (-0.4, 0.0), (0.0, 0.4), (0.0, -0.4)):
        r = estimator().estimate(simulated_cubes("carpet", v, 1.0, 3, 1)[0], 1.0)
        assert r.valid
        assert np.sign(r.vx) == np.sign(v[0]) or v[0] == 0.0
        assert np.sign(r.vy) == np.sign(v[1]) or v[1] == 0.0
        assert abs(r.vx - v[0]) < 0.03 and abs(r.vy - v[1]) < 0.03


class Level:
    """Level flight at constant velocity: radar axes = world axes (a Trajectory)."""

    def __init__(self, velocity: tuple[float, float, float]) -> None:
        self.v = np.asarray(velocity, float)

    def position(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(t)[:, None] * self.v[None, :]

    def rotation(self, t: np.ndarray) -> np.ndarray:
        return np.tile(np.eye(3), (len(t), 1, 1))

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return np.tile(self.v, (len(t), 1))


def point_scene(rng: np.random.Generator, n: int = 12) -> np.ndarray:
    """``n`` scatterers (m, radar frame) 12-55 deg off boresight at ranges 2.5 bins apart."""
    dirs = []
    for k in range(n):
        az, off = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(12, 55))
        r = 0.6 + 2.5 * k * RADAR.range_resolution_m
        dirs.append(r * np.array([math.sin(off) * math.cos(az), math.sin(off) * math.sin(az),
                                  math.cos(off)]))
    return np.array(dirs)


@pytest.mark.parametrize("refine", [0, 4])
@pytest.mark.parametrize("velocity", [(0.8, 0.0, 0.0), (-0.3, 0.5, 0.1), (0.05, -0.2, 0.0)])
def test_point_scatterers_at_known_directions(velocity: tuple[float, float, float],
                                              refine: int) -> None:
    """Each cell's direction and radial velocity are those of its scatterer; the fit returns
    the velocity. At 0.8 m/s the TDM phase of slots 2 and 3 is 0.45 / 0.9 rad: without its
    correction the directions would be off by about 0.04."""
    rng = np.random.default_rng(7)
    pos = point_scene(rng)
    synth = FmcwSynth(RADAR)
    amp = np.full(len(pos), 0.05 + 0j) * np.exp(2j * math.pi * rng.uniform(0, 1, len(pos)))
    group = Scatterers(pos, np.zeros_like(pos), amp)
    cube = synth.frame(Level(velocity), 0.0, [group])
    cube = cube + (rng.standard_normal(cube.shape) + 1j * rng.standard_normal(cube.shape)) * 2
    res = estimator(refine=refine).estimate(cube.astype(np.complex64))
    assert res.valid, res.reason
    ranges = np.linalg.norm(pos, axis=1)
    u_true = pos / ranges[:, None]
    v = np.asarray(velocity)
    checked = 0
    for u, vr, r in zip(res.cell_u, res.cell_vr_m_s, res.cell_range_m, strict=True):
        # a cell on a scatterer's own range bin (the bins between two scatterers mix them)
        own = np.flatnonzero(np.abs(ranges - r) < 0.5 * RADAR.range_resolution_m)
        if own.size != 1:
            continue
        checked += 1
        assert np.linalg.norm(u - u_true[own[0]]) < 0.02, (u, u_true[own[0]])
        assert abs(vr - (-v @ u_true[own[0]])) < 0.015, (vr, -v @ u_true[own[0]])
    assert checked >= 10
    assert abs(res.vx - v[0]) < 0.01 and abs(res.vy - v[1]) < 0.01
    assert abs(res.vz - v[2]) < 0.02


def test_lag_pairs_of_the_ods_array() -> None:
    """8 column pairs and 8 row pairs on the 12-channel grid of architecture.md 4.1."""
    pos = RADAR.board_spec.virtual_positions(RADAR.tx_order)
    xa, xb, ya, yb = lag_pairs(pos)
    assert len(xa) == 8 and len(ya) == 8
    assert np.all(pos[xb, 1] - pos[xa, 1] == 1) and np.all(pos[xb, 0] == pos[xa, 0])
    assert np.all(pos[yb, 0] - pos[ya, 0] == 1) and np.all(pos[yb, 1] == pos[ya, 1])


def noise_cube(rng: np.random.Generator, sigma: float = 10.0) -> np.ndarray:
    shape = (RADAR.loops_per_frame, 12, RADAR.samples)
    z = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    return (sigma * z).astype(np.complex64)


def test_no_floor_is_invalid() -> None:
    """Noise, TX-RX leakage and airframe returns (fixed to the radar), no floor: never a
    velocity, with or without an altitude, over many random radars."""
    est = estimator()
    alt = AltitudeEstimator(RADAR, AltitudeLimits())
    synth = FmcwSynth(RADAR)
    window = np.hanning(RADAR.samples).astype(np.float32)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        body = body_scatterers(rng)
        moving = Level((rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), 0.0))
        cube = (synth.frame(moving, 0.0, [body]) + noise_cube(rng)).astype(np.complex64)
        a = alt.estimate(cube.sum(axis=1) * window)
        for h in (None, a.altitude_m if a.valid else None, 1.0):
            r = est.estimate(cube, h)
            assert not r.valid, (seed, h, r)
            assert math.isnan(r.vx) and math.isnan(r.vy) and r.confidence == 0.0
            assert r.reason


def test_config_rejects_degenerate_cell_counts() -> None:
    with pytest.raises(ValueError, match="max_cells"):
        EgoMotionConfig(max_cells=0)


def test_bad_input_is_invalid_never_raises() -> None:
    est = estimator()
    good = simulated_cubes("carpet", (0.3, 0.0), 1.0, 1, 1)[0]
    nan = good.copy()
    nan[3, 4, 5] = np.nan
    cases = {
        "NaN": nan,
        "zero": np.zeros_like(good),
        "dtype": good.astype(np.complex128),
        "loops": good[:-1],
        "channels": good[:, :8],
    }
    for name, cube in cases.items():
        r = est.estimate(cube)
        assert not r.valid and math.isnan(r.vx) and r.reason, name
    frame = RadarFrame(good, 0, 0.0, zero_filled_bytes=100)
    r = est.estimate_frame(frame)
    assert not r.valid and "gappy" in r.reason
    assert est.estimate_frame(RadarFrame(good, 0, 0.0), 1.0).valid


def test_doppler_ambiguity() -> None:
    """1.5 m/s (below v_max = 1.84 m/s at 40hz) is measured; at 2.4 m/s oblique floor cells
    alias and the estimate is refused (never a confident wrong value)."""
    est = estimator()
    assert est.v_max_m_s == pytest.approx(1.844, abs=0.01)
    for c in simulated_cubes("carpet", (1.5, 0.0), 1.0, 4, 2):
        r = est.estimate(c, 1.0)
        assert r.valid and abs(r.vx - 1.5) < 0.03 and abs(r.vy) < 0.03, r.reason
    for c in simulated_cubes("carpet", (2.4, 0.0), 1.0, 4, 2):
        r = est.estimate(c, 1.0)
        assert not r.valid and math.isnan(r.vx) and "ambiguity" in r.reason, r


def test_evaluate_ego_motion_command_scores_all_three(monkeypatch: pytest.MonkeyPatch) -> None:
    """``batmobility evaluate ego-motion`` on a reduced grid (one run): every estimator scored
    on the same frames, the table has its rows, and the ego-motion estimate is close."""
    import batmobility.cli.evaluate_ego as ev

    monkeypatch.setattr(ev, "FLOORS", {"rough": ("carpet",)})
    monkeypatch.setattr(ev, "SPEEDS_M_S", (0.3,))
    monkeypatch.setattr(ev, "HEIGHTS_M", (1.0,))
    monkeypatch.setattr(ev, "DIRECTIONS_DEG", (90.0,))
    tables = ev.evaluate_ego_motion("40hz", 2, 1, progress=False)
    cell = tables["speed"]["rough|0.3"]
    assert cell.frames == 2 and all(len(cell.err[k]) == 2 for k in ev.ESTIMATORS)
    s = cell.summary()
    assert s["ego_err"] < 0.03 and abs(s["ego_scale"] - 1) < 0.05 and s["ego_valid"] == 1.0
    text = ev.format_tables(tables)
    assert "| rough | 0.3 |" in text and "| rough | 1.0 |" in text


@pytest.mark.parametrize("floor", ["carpet", "tile"])
def test_low_speed_scale_and_off_axis_direction(floor: str) -> None:
    """The two biases the refinement (step 6b) reduces, 30 deg off +X at 0.15 and 0.3 m/s:
    the speed scale (without it 0.90 on both floors, with it 0.98-0.99) and the pull toward
    the nearest array axis, measured as the cross-track component over the speed (without
    -0.13 carpet / -0.18 tile, with -0.07 / -0.105: reduced, not removed)."""
    est = estimator()
    scales, cross = [], []
    a = math.radians(30.0)
    for i, (speed, h) in enumerate(((0.15, 1.0), (0.15, 2.0), (0.3, 1.0), (0.3, 0.6))):
        v = (speed * math.cos(a), speed * math.sin(a))
        for c in simulated_cubes(floor, v, h, 40 + i, 3):
            r = est.estimate(c, h)
            assert r.valid, r.reason
            scales.append((r.vx * v[0] + r.vy * v[1]) / speed**2)
            cross.append((-r.vx * v[1] + r.vy * v[0]) / speed**2)
    assert abs(np.median(scales) - 1.0) < 0.035, scales
    assert abs(np.median(cross)) < 0.115, cross


def test_the_floor_airframe_ghost_does_not_inflate_the_speed_at_low_height() -> None:
    """The floor-airframe-floor multipath appears at twice a floor point's range with twice
    its doppler; at 0.3 m it shares the floor's range bins and, as inliers of the fit, made
    the speed read 4.5 % fast over asphalt (median error 0.024 m/s at 0.4 m/s). Cells beyond
    2 h that are ghosts of the near fit are dropped."""
    from onboard_agent.sim.radar.scenes import make_down_scene

    est = estimator()
    period = PROFILE.down.frame_period_ms / 1000
    scales, errs = [], []
    for seed in range(4):
        scene = make_down_scene("asphalt", np.random.default_rng(seed), 400)
        scene.ghost_gain = 0.4  # the training scenes draw 0.1-0.5
        world = ClosedLoopRadars(PROFILE, "asphalt", "open", seed=seed, budget_ms=0.0,
                                 down_scene=scene)
        asm = CubeAssembler(RADAR)
        for k in range(6):
            t = k * period
            state = TrueState(t, (0.4 * t, 0.0, -0.3), (0.4, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0,
                              True)
            e = est.estimate_frame(asm.frame_bytes(world.step(state)[0], k), 0.3)
            assert e.valid, e.reason
            scales.append(e.vx / 0.4)
            errs.append(math.hypot(e.vx - 0.4, e.vy))
    assert abs(np.median(scales) - 1.0) < 0.03, np.median(scales)
    assert np.median(errs) < 0.018, np.median(errs)
