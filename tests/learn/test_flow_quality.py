"""Physics baseline (v*sin(theta) ridge) and the PX4 flow quality."""

from __future__ import annotations

import numpy as np
import pytest
from fakedata import render_heatmap
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from onboard_agent.dsp.flow_quality import (
    BaselineEstimate,
    HeatmapAxes,
    QualityConfig,
    baseline_velocity,
    ego_quality,
    flow_quality,
    fuse,
    learned_noise,
    px4_quality,
)
from onboard_agent.dsp.resize import area_weights
from onboard_agent.flight.params import recommended_for_profile
from onboard_agent.radar.profile import available_profiles, load_profile, shipped_profile


def test_axes_follow_the_fftshift_and_angle_grid_conventions() -> None:
    p = load_profile("40hz")
    ax = HeatmapAxes.from_profile(p)
    nd, v_res = p.fifo_loops, p.fifo_v_res_m_s
    # Row i of the resized map averages original bins; after fftshift bin d is
    # (d - Nd // 2) * v_res (Nd = 111 is odd here: the centre bin is exactly zero doppler).
    expect = area_weights(nd, p.flow.heatmap_rows) @ ((np.arange(nd) - nd // 2) * v_res)
    np.testing.assert_allclose(ax.v_r_m_s, expect, atol=0.05 * v_res)
    assert ax.v_r_m_s[0] < 0 < ax.v_r_m_s[-1]
    assert ax.theta_rad[0] < 0 < ax.theta_rad[-1]
    np.testing.assert_allclose(ax.theta_rad, -ax.theta_rad[::-1], atol=1e-12)
    assert ax.v_max_m_s == pytest.approx(p.down.v_max_m_s, rel=0.05)
    assert ax.log_span == 15.0


def _line_heatmap(ax: HeatmapAxes, v: tuple[float, float], v_z: float = 0.0) -> np.ndarray:
    """Gaussian ridge at v_r = -v sin(theta) + v_z cos(theta) on a 0.1 floor, log window."""
    h = np.full((2, ax.v_r_m_s.size, ax.theta_rad.size), 0.1)
    for c in range(2):
        ridge = -v[c] * np.sin(ax.theta_rad) + v_z * np.cos(ax.theta_rad)
        h[c] += 0.7 * np.exp(-(((ax.v_r_m_s[:, None] - ridge[None]) / 0.08) ** 2))
    return h.astype(np.float32)


@pytest.mark.parametrize("name", available_profiles())
def test_clean_ridge_gives_velocity_and_climb(name: str) -> None:
    ax = HeatmapAxes.from_profile(load_profile(name))
    est = baseline_velocity(_line_heatmap(ax, (0.8, -0.5), v_z=0.2), ax)
    np.testing.assert_allclose(est.velocity, [0.8, -0.5], atol=0.05)
    assert est.v_z == pytest.approx(0.2, abs=0.05)
    assert est.contrast == pytest.approx(0.7, abs=0.05)


def test_recovers_velocity_from_bartlett_heatmaps_of_rough_ground() -> None:
    """Independent check of the sign conventions: heatmaps made by doppler FFT + Bartlett
    beams of point scatterers (approaching = negative doppler, exp(-j pi k sin theta))."""
    p = load_profile("40hz")
    ax = HeatmapAxes.from_profile(p)
    rng = np.random.default_rng(5)
    v = rng.uniform(-1.2, 1.2, (24, 2))
    h = np.stack([render_heatmap(p, (a, b), "rough", rng) for a, b in v])
    est = baseline_velocity(h, ax).velocity
    assert np.median(np.abs(est - v)) < 0.12
    assert np.mean(np.sign(est) == np.sign(v)) > 0.9
    slope = np.polyfit(v.ravel(), est.ravel(), 1)[0]
    assert 0.8 < slope < 1.15


heatmaps = arrays(np.float32, (2, 12, 24), elements=st.floats(0, 1, width=32))


@settings(max_examples=40, deadline=None)
@given(h=heatmaps)
def test_mirroring_angles_negates_that_axis(h: np.ndarray) -> None:
    ax = HeatmapAxes.from_profile(load_profile("50hz"))
    est = baseline_velocity(h, ax)
    flipped = h.copy()
    flipped[0] = flipped[0, :, ::-1]
    f = baseline_velocity(flipped, ax)
    assert f.velocity[0] == pytest.approx(-est.velocity[0], abs=1e-4)
    assert f.velocity[1] == pytest.approx(est.velocity[1], abs=1e-6)
    assert np.all(np.isfinite(est.velocity)) and np.all(est.residual >= 0)


def test_flat_heatmap_gives_zero_and_batch_matches_single() -> None:
    ax = HeatmapAxes.from_profile(load_profile("50hz"))
    flat = baseline_velocity(np.full((2, 12, 24), 0.3, np.float32), ax)
    np.testing.assert_array_equal(flat.velocity, [0.0, 0.0])
    assert flat.contrast == 0.0
    batch = np.stack([_line_heatmap(ax, (0.5, 0.2)), _line_heatmap(ax, (-1.0, 0.9))])
    b = baseline_velocity(batch, ax)
    np.testing.assert_allclose(b.velocity[1], baseline_velocity(batch[1], ax).velocity)
    with pytest.raises(ValueError, match="does not match the axes"):
        baseline_velocity(np.zeros((2, 24, 24)), ax)


def _est(v: tuple[float, float], contrast: float) -> BaselineEstimate:
    return BaselineEstimate(np.array(v, np.float32), np.array(0, np.float32),
                            np.array(contrast, np.float32),
                            np.zeros(2, np.float32))


def _ekf2_flow_noise(quality: int) -> float:
    """EKF2's flow noise for a quality (PX4 ``calcOptFlowMeasVar``, the recommended params)."""
    p = {x.name: x.value for x in recommended_for_profile(shipped_profile("40hz"))}
    n_min, n_max, qmin = max(p["EKF2_OF_N_MIN"], 0.05), p["EKF2_OF_N_MAX"], p["EKF2_OF_QMIN"]
    w = min(max((quality - qmin) / (255 - qmin), 0.0), 1.0)
    return n_min * w + n_max * (1 - w)


@given(noise=st.floats(0.05, 0.5), alt=st.floats(0.15, 4.0))
def test_quality_tells_ekf2_the_predicted_noise(noise: float, alt: float) -> None:
    # the quality sent is the one at which PX4 assumes that noise, within one quality step
    q = px4_quality(noise, alt)
    assert 1 <= q <= 255
    assert abs(_ekf2_flow_noise(q) - noise) <= 0.5 * (0.5 - 0.05) / 254 + 1e-9


def test_quality_parameters_are_the_ones_px4_is_given() -> None:
    p = {x.name: x.value for x in recommended_for_profile(shipped_profile("40hz"))}
    cfg = QualityConfig()
    assert (cfg.px4_noise_min_rad_s, cfg.px4_noise_max_rad_s, cfg.px4_quality_min) == (
        p["EKF2_OF_N_MIN"], p["EKF2_OF_N_MAX"], p["EKF2_OF_QMIN"])


def test_ego_quality_is_the_angular_noise_of_its_standard_error() -> None:
    cfg = QualityConfig()
    assert ego_quality(0.01, 1.0) == 255  # 0.015 rad/s: below what PX4 can be told
    # the same velocity error is a larger angular error low over the floor
    sigma = 0.02
    qs = [ego_quality(sigma, h) for h in (2.0, 1.0, 0.6, 0.3, 0.2)]
    assert qs == sorted(qs, reverse=True) and qs[0] == 255 and qs[-1] < 200
    n = cfg.ego_noise_scale * sigma / 0.3
    assert abs(_ekf2_flow_noise(qs[3]) - n) < 0.001
    assert ego_quality(sigma, 0.1) == 0 and ego_quality(float("nan"), 1.0) == 0
    assert ego_quality(1.0, 1.0) == 1  # valid but very noisy: fused at PX4's worst noise


def test_quality_factors() -> None:
    cfg = QualityConfig()
    good = _est((0.5, 0.0), 0.5)
    full = px4_quality(cfg.learned_noise_m_s / 1.0, 1.0)
    assert flow_quality((0.5, 0.0), good, 1.0) == full
    assert flow_quality((0.5, 0.0), good, 0.5) == px4_quality(cfg.learned_noise_m_s / 0.5, 0.5)
    assert flow_quality((0.5, 0.0), good, 0.05) == 0  # below min altitude
    assert flow_quality((0.5, 0.0), good, 9.0) == 0  # above max altitude
    assert flow_quality((0.5, 0.0), good, float("nan")) == 0
    assert flow_quality((float("nan"), 0.0), good, 1.0) == 0
    assert flow_quality((0.5, 0.0), _est((0.5, 0.0), 0.01), 1.0) == 0  # no signal
    half = cfg.contrast_low + 0.5 * (cfg.contrast_high - cfg.contrast_low)
    assert flow_quality((0.5, 0.0), _est((0.5, 0.0), half), 1.0) == px4_quality(
        cfg.learned_noise_m_s / 0.5, 1.0)  # half the signal: twice the noise
    far = flow_quality((0.5, 0.0), _est((-1.5, 1.0), 0.5), 1.0)
    assert far == px4_quality(cfg.learned_noise_m_s / cfg.disagree_floor, 1.0)


@settings(max_examples=60, deadline=None)
@given(v=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
       b=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
       c=st.floats(0, 1), alt=st.floats(0, 6))
def test_quality_is_bounded_and_monotonic_in_agreement(v, b, c, alt) -> None:
    q = flow_quality(v, _est(b, c), alt)
    assert 0 <= q <= 255
    assert flow_quality(v, _est(v, c), alt) >= q  # perfect agreement is never worse


@settings(max_examples=60, deadline=None)
@given(profile=st.sampled_from(available_profiles()), seed=st.integers(0, 2**31),
       power=st.floats(0.5, 8.0))
def test_compiled_single_heatmap_baseline_equals_the_numpy_batch(profile: str, seed: int,
                                                                  power: float) -> None:
    # one heatmap takes the compiled kernel, a batch the numpy expressions that define it
    ax = HeatmapAxes.from_profile(load_profile(profile))
    rng = np.random.default_rng(seed)
    h = (rng.random((2, ax.v_r_m_s.size, ax.theta_rad.size)) ** power).astype(np.float32)
    one, batch = baseline_velocity(h, ax), baseline_velocity(h[None], ax)
    for name in ("velocity", "v_z", "contrast", "residual"):
        np.testing.assert_allclose(np.asarray(getattr(one, name)),
                                   np.asarray(getattr(batch, name))[0], rtol=1e-5, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.001, 0.5), st.floats(-2, 2),
       st.floats(-2, 2), st.floats(0.001, 0.5))
def test_fuse_is_the_inverse_variance_mean(ex: float, ey: float, se: float, mx: float,
                                           my: float, sm: float) -> None:
    (vx, vy), s = fuse((ex, ey), se, (mx, my), sm)
    w = (1 / se**2) / (1 / se**2 + 1 / sm**2)
    assert vx == pytest.approx(w * ex + (1 - w) * mx, abs=1e-9)
    assert vy == pytest.approx(w * ey + (1 - w) * my, abs=1e-9)
    assert s <= min(se, sm) + 1e-12
    assert s == pytest.approx((se**-2 + sm**-2) ** -0.5)


def test_fuse_ignores_a_model_without_signal() -> None:
    flat = BaselineEstimate(np.zeros(2), 0.0, 0.0, 0.0)  # contrast 0: no signal
    noise = learned_noise((0.4, 0.1), flat)
    assert noise == float("inf")
    assert fuse((0.3, 0.0), 0.01, (0.4, 0.1), noise) == ((0.3, 0.0), 0.01)
    full = BaselineEstimate(np.array([0.4, 0.1]), 0.0, 0.5, 0.0)
    assert learned_noise((0.4, 0.1), full) == pytest.approx(QualityConfig().learned_noise_m_s)
