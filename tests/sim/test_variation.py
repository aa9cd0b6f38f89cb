"""Physics variation of the training data: each receiver and antenna error does what its
physics says, the wide datasets keep their labels, and the held-out evaluation stays outside
the trained spans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from batmobility.cli.evaluate_heldout import CONDITIONS
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.datasets.dataset import collision_sim, flow_job
from onboard_agent.sim.radar import motion, variation
from onboard_agent.sim.radar.adc import AdcStage
from onboard_agent.sim.radar.fmcw import FmcwSynth, Impairments, Pose, Scatterers
from onboard_agent.sim.radar.materials import OBSTACLE_MATERIALS
from onboard_agent.sim.radar.scenes import FrontScene
from onboard_agent.sim.radar.surfaces import Plane

RADAR = load_profile("40hz").down


def _tone(f_bins: int) -> np.ndarray:
    """A calibrated-domain cube holding one complex tone of ``f_bins`` cycles per chirp."""
    n = np.arange(RADAR.samples)
    tone = np.exp(2j * math.pi * f_bins * n / RADAR.samples) * 1000.0
    return np.broadcast_to(tone, (RADAR.loops_per_frame, RADAR.num_virtual, RADAR.samples))


@pytest.mark.parametrize(("g_db", "phi_deg"), [(0.5, 0.0), (0.0, 5.0), (-0.3, -3.0)])
def test_iq_imbalance_makes_the_image_its_formula_gives(g_db: float, phi_deg: float) -> None:
    imp = Impairments(noise_counts=0.0, iq_gain_db=np.full(RADAR.num_rx, g_db),
                      iq_phase_deg=np.full(RADAR.num_rx, phi_deg))
    f = 37
    raw = AdcStage(RADAR).codes(_tone(f).astype(np.complex64), imp, np.random.default_rng(0))
    spec = np.fft.fft(raw[0, 0])
    measured = abs(spec[-f]) ** 2 / abs(spec[f]) ** 2
    g, phi = 10 ** (g_db / 20), math.radians(phi_deg)
    expected = (1 + g * g - 2 * g * math.cos(phi)) / (1 + g * g + 2 * g * math.cos(phi))
    assert measured == pytest.approx(expected, rel=1e-3)
    assert 10 * math.log10(expected) < -25  # the span's worst case keeps 25 dB rejection


def test_dc_offset_lands_in_every_chirp_of_its_rx() -> None:
    dc = np.array([3 + 4j, -10.0, 0.5j, 7.0])
    imp = Impairments(noise_counts=0.0, dc_offset=dc)
    zero = np.zeros((RADAR.loops_per_frame, RADAR.num_virtual, RADAR.samples), np.complex64)
    raw = AdcStage(RADAR).codes(zero, imp, np.random.default_rng(0))
    means = raw.mean(axis=(0, 2))
    assert np.allclose(means, np.tile(dc, RADAR.num_tx), atol=1e-4)


def test_phase_noise_is_one_lo_per_chirp() -> None:
    tone = _tone(20).astype(np.complex64)
    ref = AdcStage(RADAR).codes(tone, Impairments(noise_counts=0.0), np.random.default_rng(1))
    imp = Impairments(noise_counts=0.0, phase_noise_deg=2.0)
    raw = AdcStage(RADAR).codes(tone, imp, np.random.default_rng(1))
    ph = np.angle(raw[:, :, 0] / ref[:, :, 0])  # (loops, V)
    per_chirp = ph.reshape(RADAR.loops_per_frame, RADAR.num_tx, RADAR.num_rx)
    assert np.allclose(per_chirp, per_chirp[..., :1], atol=1e-5)  # the same on every RX
    assert np.degrees(np.std(per_chirp[..., 0])) == pytest.approx(2.0, rel=0.25)


def test_element_position_error_is_a_direction_dependent_phase() -> None:
    synth = FmcwSynth(RADAR)
    traj = motion.constant((0.0, 0.0, 0.0), 1.0, 0.2)
    rot = traj.rotation(np.array([0.0]))[0]
    err = np.random.default_rng(3).normal(0, 0.05, (RADAR.num_virtual, 2))
    for u in (np.array([0.0, 0.0, 1.0]), np.array([0.5, 0.0, math.sqrt(0.75)])):
        p = np.array([0.0, 0.0, -1.0]) + 1.0 * (rot @ u)
        sc = [Scatterers(p[None], np.zeros((1, 3)), np.array([0.05 + 0j]))]
        a = synth.frame(traj, 0.0, sc, Impairments())
        b = synth.frame(traj, 0.0, sc, Impairments(position_error=err))
        dphi = np.angle(b[0, :, 10] / a[0, :, 10])
        want = -math.pi * synth._pitch * (err[:, 1] * u[0] + err[:, 0] * u[1])
        assert np.allclose(np.angle(np.exp(1j * (dphi - want))), 0.0, atol=2e-3)


def test_pattern_scale_narrows_the_beam() -> None:
    synth = FmcwSynth(RADAR)
    u = np.array([[math.sin(0.8), 0.0, math.cos(0.8)], [0.0, 0.0, 1.0]])
    g1 = synth.element_gain(u)
    g2 = synth.element_gain(u, (1.4, 1.0))
    assert g2[1] == g1[1] == 1.0
    assert g2[0] == pytest.approx(g1[0] ** 1.4)


def test_vibration_moves_the_radar_and_keeps_its_mean_path() -> None:
    base = motion.constant((0.3, 0.0, 0.0), 1.0, 1.0)
    vib = variation.Vibrating(base, 20e-6, 150.0, np.array([0.0, 0.0, 1.0]), 0.3)
    t = np.linspace(0.1, 0.9, 40001)
    dz = vib.position(t)[:, 2] - base.position(t)[:, 2]
    assert np.max(np.abs(dz)) == pytest.approx(20e-6, rel=1e-3)
    v_fd = np.gradient(vib.position(t)[:, 2], t)
    assert np.allclose(v_fd[5:-5], vib.velocity(t)[5:-5, 2], rtol=1e-3, atol=1e-5)
    period = np.linspace(0.2, 0.2 + 1 / 150.0, 400, endpoint=False)
    assert abs(float(np.mean(vib.velocity(period)[:, 2]))) < 1e-4


def test_spans_draw_inside_their_ranges() -> None:
    rng = np.random.default_rng(0)
    for name, span in variation.DOWN_SPANS.items():
        x = np.array([span.draw(rng) for _ in range(200)])
        assert np.all((x >= span.lo) & (x <= span.hi)), name
        assert span.why, name


def test_a_wide_units_receive_gain_scales_its_noise_with_its_signal() -> None:
    """Regression (2026-12-25): the wide span's gain scaled the signal alone, so a -20 dB
    unit also lost 20 dB of SNR. The signal-to-noise ratio of a drawn unit (signal gain
    against noise, dB) must now stay inside what the unit gain and the noise figure span,
    whatever its receive gain."""
    s = variation.DOWN_SPANS
    rng = np.random.default_rng(3)
    imps = [variation.wide_impairments(rng, RADAR) for _ in range(400)]
    gain = np.array([i.gain_db for i in imps])
    snr = gain - 20 * np.log10([i.noise_counts for i in imps])
    lo = s["unit_gain_db"].lo - 20 * math.log10(s["noise_counts"].hi)
    hi = s["unit_gain_db"].hi - 20 * math.log10(s["noise_counts"].lo)
    assert np.all((snr >= lo - 1e-9) & (snr <= hi + 1e-9))
    assert gain.min() < -15 and gain.max() > 7  # the receive gain still spans -20..+10 dB
    assert abs(float(np.corrcoef(gain, snr)[0, 1])) < 0.4


def test_held_out_conditions_stay_outside_the_trained_spans() -> None:
    s = variation.DOWN_SPANS
    assert CONDITIONS["tilted"].tilt_deg > s["tilt_deg"].hi
    assert CONDITIONS["miscalibrated"].severity > s["residual"].hi
    clutter = CONDITIONS["cluttered"].clutter_objects
    assert clutter is not None and clutter > s["clutter"].hi
    assert CONDITIONS["textured"].texture_scale > s["texture"].hi


def test_wide_physics_changes_the_frames_not_the_labels() -> None:
    a = flow_job("40hz", 2, "train", 5, "nominal", n_ground=600)
    b = flow_job("40hz", 2, "train", 5, "wide", n_ground=600)
    for k in ("velocity", "altitude", "flow", "surface"):
        assert np.array_equal(a[k], b[k]), k
    assert not np.allclose(a["heatmaps"], b["heatmaps"], atol=0.02)
    c = flow_job("40hz", 2, "train", 5, "wide", n_ground=600)
    assert all(np.array_equal(b[k], c[k]) for k in b)


def test_wide_forward_scene_keeps_the_labels_and_changes_the_returns() -> None:
    prof = load_profile("40hz")
    nominal = collision_sim(prof, 0, "train", 3)
    wide = collision_sim(prof, 0, "train", 3, physics="wide")
    assert isinstance(wide.scene, FrontScene)
    assert len(wide.scene.obstacle_gain) == len(wide.scene.obstacles)
    for k in range(2):  # the same walk: the labels of the same frame are the walk's
        assert np.array_equal(nominal.truth(k).velocity, wide.truth(k).velocity)
    cube = wide.cube(0)
    assert np.all(np.isfinite(cube)) and np.abs(cube).max() > 0


def test_shadow_and_ceiling_act_where_they_should() -> None:
    rng = np.random.default_rng(0)
    start = Pose(0.0, np.array([0.0, 0.0, -1.0]), motion.MOUNT_FRONT, np.zeros(3))
    scene = variation.wide_front_scene(rng, start)
    scene.shadow, scene.ceiling, scene.obstacle_gain = None, None, ()
    scene.bounce_gain = 0.0
    base = sum(len(g) for g in scene.scatterers(start))
    amp = np.concatenate([g.amp for g in scene.obstacles[0].scatterers(start)])
    scene.obstacle_gain = (2.0,) + (1.0,) * (len(scene.obstacles) - 1)
    scaled = np.concatenate([g.amp for g in scene.scatterers(start)[:len(
        scene.obstacles[0].scatterers(start))]])
    assert np.allclose(np.abs(scaled), 2.0 * np.abs(amp))
    scene.obstacle_gain = ()
    scene.shadow = (-math.pi, 2 * math.pi, 20.0)  # everything in front: 20 dB down
    shaded = np.concatenate([g.amp for g in scene.scatterers(start)[:len(
        scene.obstacles[0].scatterers(start))]])
    assert np.allclose(np.abs(shaded), 0.1 * np.abs(amp))
    scene.shadow = None
    scene.ceiling = Plane(np.array([0.0, 0.0, -2.5]), np.array([1.0, 0, 0]),
                          np.array([0, 1.0, 0]), OBSTACLE_MATERIALS["drywall"])
    groups = scene.scatterers(start)
    assert sum(len(g) for g in groups) > base
    on_ceiling = [g for g in groups if len(g) and np.allclose(g.pos[:, 2], -2.5)]
    assert len(on_ceiling) == 1 and len(on_ceiling[0]) > 50
    ahead = start.to_radar(on_ceiling[0].pos)[:, 2]
    assert np.all(ahead > 0)  # drawn in the forward sector, as the floor
