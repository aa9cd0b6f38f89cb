"""Scene physics through the project's DSP: the surface-parallel doppler signature, smooth vs
rough floors, surface sampling, and forward obstacle labels against geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.fmcw import Impairments, Pose
from onboard_agent.sim.radar.materials import SURFACES
from onboard_agent.sim.radar.obstacles import Panel, Person, Slab, wall
from onboard_agent.sim.radar.scenes import FrontScene, body_scatterers, make_down_scene
from onboard_agent.sim.radar.simulator import RadarSim
from onboard_agent.sim.radar.surfaces import Plane, SampledPlane

PROFILE = load_profile("40hz")


def _heatmap(surface: str, velocity: tuple[float, float, float], seed: int = 1,
             altitude: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    traj = motion.constant(velocity, altitude, 0.2)
    scene = make_down_scene(surface, rng, 1500, vary=False)
    sim = RadarSim(PROFILE.down, scene, traj, Impairments(noise_counts=6.0), rng)
    asm, proc = CubeAssembler(PROFILE.down), FlowProcessor(PROFILE)
    out = None
    for k in range(3):
        out = proc.update(asm.frame_bytes(sim.raw(k), k).cube)
    assert out is not None and out.heatmap is not None
    return out.heatmap


def _signature(h: np.ndarray) -> float:
    """Weighted mean of doppler x sin(angle): < 0 for the approaching-at-+theta pattern."""
    rows = np.arange(h.shape[0]) - (h.shape[0] - 1) / 2
    cols = np.sin(np.radians(np.linspace(-60, 60, h.shape[1])))
    w = h - h.min()
    return float((w * rows[:, None] * cols[None, :]).sum() / w.sum())


@pytest.mark.parametrize(("velocity", "axis"), [((0.8, 0, 0), 0), ((0, 0.8, 0), 1)])
def test_motion_gives_v_sin_theta_signature(velocity: tuple[float, float, float],
                                            axis: int) -> None:
    """+X motion: X heatmap doppler falls with angle (approaching ground ahead -> negative
    doppler at +theta); the other axis shows no such slope. Reversed motion flips it."""
    h = _heatmap("carpet", velocity)
    other = 1 - axis
    assert _signature(h[axis]) < -0.25
    assert abs(_signature(h[other])) < 0.1
    back = _heatmap("carpet", tuple(-v for v in velocity))  # type: ignore[arg-type]
    assert _signature(back[axis]) > 0.25


def test_faster_motion_spreads_doppler_further() -> None:
    slow, fast = _heatmap("carpet", (0.4, 0, 0)), _heatmap("carpet", (1.2, 0, 0))
    assert _signature(fast[0]) < _signature(slow[0]) < 0


def test_smooth_floor_weaker_oblique_than_rough() -> None:
    """Oblique (|theta| > 25 deg) heatmap power is lower on metal/whiteboard than on carpet,
    and the sigma0 models say the same at 40 deg while smooth is stronger at nadir."""
    cols = np.linspace(-60, 60, 24)
    oblique = np.abs(cols) > 25
    rough = _heatmap("carpet", (0.8, 0.0, 0.0))[0][:, oblique].mean()
    for smooth in ("metal", "whiteboard"):
        assert _heatmap(smooth, (0.8, 0.0, 0.0))[0][:, oblique].mean() < rough - 0.05
    c40, c0 = np.array([math.cos(math.radians(40))]), np.array([1.0])
    for s in ("whiteboard", "metal", "polished_floor"):
        assert SURFACES[s].sigma0(c40)[0] < 0.01 * SURFACES["carpet"].sigma0(c40)[0]
        assert SURFACES[s].sigma0(c0)[0] > SURFACES["carpet"].sigma0(c0)[0]


@pytest.mark.parametrize("name", ["carpet", "concrete", "foam"])
def test_surface_sampling_is_unbiased(name: str) -> None:
    """sum sigma0 dA over the facets estimates the surface integral within 10 %."""
    plane = Plane(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), SURFACES[name])
    h = 1.3
    est = []
    for seed in range(4):
        sp = SampledPlane.sample(plane, np.array([0, 0, -h]), 20000,
                                 np.random.default_rng(seed), n_glint=0)
        cos = h / np.linalg.norm(sp.pos - np.array([0, 0, -h]), axis=1)
        est.append(float((SURFACES[name].sigma0(cos) * sp.area * cos**4).sum()))
    # reference: integral over the ground of sigma0 cos^4 dA, by a fine polar grid
    th = np.linspace(0, math.radians(80), 4000)
    rho = h * np.tan(th)
    dA = 2 * math.pi * rho * np.gradient(rho)
    ref = float((SURFACES[name].sigma0(np.cos(th)) * np.cos(th) ** 4 * dA).sum())
    assert abs(np.mean(est) / ref - 1) < 0.1


def _front(obstacles: list) -> tuple[FrontScene, Pose]:
    rng = np.random.default_rng(0)
    scene = FrontScene(obstacles, SURFACES["concrete"], rng, body_scatterers(rng))
    traj = motion.constant((0.0, 0.0, 0.0), 1.0, 0.1, mount=motion.MOUNT_FRONT)
    return scene, Pose.of(traj, 0.0)


def _panel_at(r: float, az_deg: float, width: float, material: str = "drywall") -> Panel:
    from onboard_agent.sim.radar.materials import OBSTACLE_MATERIALS

    az = math.radians(az_deg)
    c = np.array([r * math.cos(az), r * math.sin(az), -1.0])
    facing = np.array([-math.sin(az), math.cos(az), 0.0])  # perpendicular to the line of sight
    return Panel(Plane(c, facing, np.array([0, 0, 1.0]), OBSTACLE_MATERIALS[material],
                       (width / 2, 0.5)), material, np.random.default_rng(1), 100)


@pytest.mark.parametrize(("r", "az", "expected"), [
    (0.7, 30.0, [False, False, True]),
    (0.7, -30.0, [True, False, False]),
    (0.6, 0.0, [False, True, False]),
    (1.5, 0.0, [False, False, False]),
    (0.95, 0.0, [False, True, False]),
])
def test_labels_match_geometry(r: float, az: float, expected: list[bool]) -> None:
    scene, pose = _front([_panel_at(r, az, 0.2)])
    present, mats, dist = scene.labels(pose)
    assert present.tolist() == expected
    k = int(np.argmax(expected)) if any(expected) else None
    if k is not None:
        assert mats[k] == "drywall"
        assert abs(dist[k] - r) < 0.02
    assert all(np.isinf(d) for d, m in zip(dist, mats, strict=True) if m == "none")


def test_wide_wall_fills_all_sectors_and_person_moves() -> None:
    scene, pose = _front([_panel_at(0.5, 0.0, 4.0)])
    assert scene.labels(pose)[0].all()
    person = Person(np.array([0.8, 0.0]), 0.2, 1.8, np.array([1.0, 0.0, 0.0]),
                    np.random.default_rng(2))
    scene, pose = _front([person])
    assert scene.labels(pose)[0].tolist() == [False, True, False]
    later = Pose(1.0, pose.position, pose.rotation, pose.velocity)
    assert scene.labels(later)[0].tolist() == [False, False, False]


def test_double_bounce_ghost_at_twice_range_and_doppler() -> None:
    """Over a mirror-like floor the floor-airframe-floor ghost sits at twice the altitude
    with twice the (descent) doppler."""
    from dataclasses import replace

    from onboard_agent.sim.radar.fmcw import FmcwSynth

    radar = PROFILE.down
    rng = np.random.default_rng(0)
    scene = replace(make_down_scene("metal", rng, 300, vary=False), ghost_gain=0.5)
    traj = motion.constant((0.0, 0.0, 0.4), 1.2, 0.2)  # descending at 0.4 m/s
    pose = Pose.of(traj, 0.01)
    cube = FmcwSynth(radar).frame(traj, 0.0, scene.scatterers(pose))
    spec = np.fft.fft(cube * np.hanning(cube.shape[-1]), axis=-1)  # range bins
    rp = np.abs(spec).sum(axis=(0, 1))
    dr = radar.range_resolution_m
    k1, k2, k_between = round(1.2 / dr), round(2.4 / dr), round(1.8 / dr)
    assert rp[k2] > 3 * rp[k_between]
    loops = cube.shape[0]

    def dop_bin(k: int) -> int:
        d = np.abs(np.fft.fftshift(np.fft.fft(spec[:, :, k], axis=0), axes=0)).sum(axis=1)
        return int(np.argmax(d)) - loops // 2

    f1 = -2 * 0.4 / radar.wavelength_m * loops * radar.loop_time_us * 1e-6  # approaching
    assert abs(dop_bin(k1) - f1) <= 1
    assert abs(dop_bin(k2) - 2 * f1) <= 1


@pytest.mark.parametrize("material", ["metal", "net", "drywall", "glass"])
def test_panel_seen_edge_on_returns_from_its_end(material: str) -> None:
    """A panel pointing straight at the radar shows its end face (frame, post, wall end) at
    the end's range; the same panel without ends (a zero-thickness sheet) returns ~nothing
    there."""
    from onboard_agent.sim.radar.fmcw import FmcwSynth

    radar = PROFILE.front
    rng = np.random.default_rng(3)
    traj = motion.constant((0.0, 0.0, 0.0), 1.0, 0.1, mount=motion.MOUNT_FRONT)
    pose = Pose.of(traj, 0.0)
    fwd = pose.rotation[:, 2].copy()
    fwd[2] = 0.0
    near = 0.7
    slab = wall(rng, material, pose.position[:2] + (near + 0.6) * fwd[:2], fwd, 1.2, 2.0, 250)
    synth = FmcwSynth(radar)

    def range_profile(ob: Slab) -> np.ndarray:
        cube = synth.frame(traj, 0.0, ob.scatterers(pose))
        spec = np.fft.fft(cube * np.hanning(cube.shape[-1]), axis=-1)
        return np.abs(spec).sum(axis=(0, 1))

    with_ends = range_profile(slab)
    sheet = range_profile(Slab(slab.face, []))
    k = round(near / radar.range_resolution_m)
    peak = with_ends[k - 1 : k + 2].max()
    assert peak > 10 * sheet[k - 1 : k + 2].max()
    assert int(np.argmax(with_ends[: round(3.0 / radar.range_resolution_m)])) in range(k - 1, k + 2)


@pytest.mark.parametrize(("r", "az", "sector"), [(0.7, 30.0, 2), (0.5, -25.0, 0), (0.8, 0.0, 1)])
def test_surface_returns_lie_on_the_panel(r: float, az: float, sector: int) -> None:
    """The avoidance memory's input: the returns the Capon map gives for a panel lie on the
    panel (within a range bin and a few degrees), in the radar frame (forward, right)."""
    from onboard_agent.dsp.capon import CaponProcessor
    from onboard_agent.sim.radar.fmcw import FmcwSynth

    panel = _panel_at(r, az, 0.3)
    scene, pose = _front([panel])
    traj = motion.constant((0.0, 0.0, 0.0), 1.0, 0.1, mount=motion.MOUNT_FRONT)
    cube = FmcwSynth(PROFILE.front).frame(traj, 0.0, scene.scatterers(pose))
    proc = CaponProcessor(PROFILE)
    returns = proc.returns(proc.update(cube), 0.2, 1.2)
    pts = returns[sector]
    assert len(pts) >= 3
    a = math.radians(az)
    centre = np.array([r * math.cos(a), r * math.sin(a)])
    along = np.array([-math.sin(a), math.cos(a)])  # the panel's width direction
    rel = pts - centre
    assert np.abs(rel @ along).max() < 0.15 + 0.1  # within its half-width (+ a beam's smear)
    assert np.abs(rel @ np.array([math.cos(a), math.sin(a)])).max() < 0.1  # range: one bin
    for k, other in enumerate(returns):  # any other sector's returns are this panel's too
        if k != sector and len(other):
            assert np.abs(np.hypot(*other.T) - r).max() < 0.12
