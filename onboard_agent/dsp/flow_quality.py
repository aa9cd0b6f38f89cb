"""Physics baseline velocity from a doppler-angle heatmap, and the flow quality sent to PX4.

Heatmap convention (the DSP's output, docs/architecture.md 4.1, docs/dsp.md): float32
``(2, M, N)``, channel 0 = X sub-array, 1 = Y; rows are doppler bins from low to high (row
``M/2`` ~ zero doppler after fftshift), columns are angles ``-theta_max..+theta_max`` with
positive angles toward +X (or +Y). A ground point at angle theta from nadir in the plane of
an axis has range rate ``v_r = -v sin(theta) + v_z cos(theta)`` (approaching = negative
doppler), so a rough floor draws a band along ``v_r = -v sin(theta)``.

The baseline is not learned: it undoes the heatmap's log-power window (pixel = (ln P - lo) /
(hi - lo)), raises the power to ``sharpness`` so the band's ridge dominates the array's
sidelobes, subtracts the noise floor (median), takes the power-weighted doppler centroid of
each angle column (the ridge of the v*sin(theta) envelope) and fits
``v_r = a sin(theta) + b cos(theta)`` by weighted least squares; ``v = -a`` and ``v_z = b``.
It is exact on clean diffuse ground and degrades on smooth surfaces (power only near nadir)
and in clutter, which is why the paper learns the mapping; here it is the sanity monitor and
one input of :func:`flow_quality`. numpy (and one compiled kernel) only: this module is on
the flight path.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from onboard_agent.dsp import kernels
from onboard_agent.dsp.geometry import angle_grid_deg
from onboard_agent.dsp.resize import area_axis
from onboard_agent.radar.profile import Profile


@dataclass(frozen=True)
class HeatmapAxes:
    """Physical coordinates of heatmap rows and columns.

    ``v_r_m_s[i]``: radial velocity (m/s, receding positive) at the centre of row i (the
    row edges of :meth:`Profile.doppler_row_edges_m_s`); ``theta_rad[j]``: angle (rad,
    positive toward +X/+Y) at the centre of column j. Columns of a resized map are
    area-averages of the original angles (:func:`onboard_agent.dsp.resize.area_axis`).
    """

    v_r_m_s: np.ndarray
    theta_rad: np.ndarray
    log_span: float = 15.0  # hi - lo of the profile's ln-power window


    @classmethod
    def from_profile(cls, profile: Profile) -> HeatmapAxes:
        """The axes of the DSP's heatmaps for ``profile`` (same grids as dsp.flow)."""
        flow = profile.flow
        edges = profile.doppler_row_edges_m_s()
        v_r = (edges[:-1] + edges[1:]) / 2.0
        angles = angle_grid_deg(flow.theta_max_deg, flow.theta_res_deg)
        theta = np.deg2rad(area_axis(angles, flow.heatmap_cols))
        lo, hi = flow.log_power_range
        return cls(v_r_m_s=v_r, theta_rad=theta, log_span=hi - lo)

    @functools.cached_property
    def sin_theta(self) -> np.ndarray:
        return np.ascontiguousarray(np.sin(self.theta_rad), dtype=np.float64)

    @functools.cached_property
    def cos_theta(self) -> np.ndarray:
        return np.ascontiguousarray(np.cos(self.theta_rad), dtype=np.float64)

    @property
    def v_max_m_s(self) -> float:
        """Largest radial speed on the doppler axis (m/s)."""
        return float(np.max(np.abs(self.v_r_m_s)))


@dataclass(frozen=True)
class BaselineEstimate:
    """Baseline velocity for a batch: arrays of shape (B,) (or scalars for one heatmap).

    ``velocity``: (B, 2) m/s array frame; ``v_z``: (B,) m/s, climbing positive (mean of both
    axes); ``contrast``: (B,) band peak above the noise floor in heatmap units (0..1);
    ``residual``: (B, 2) weighted rms misfit of the ridge to the fitted sinusoid, m/s.
    """

    velocity: np.ndarray
    v_z: np.ndarray
    contrast: np.ndarray
    residual: np.ndarray


def baseline_velocity(
    heatmaps: np.ndarray, axes: HeatmapAxes, sharpness: float = 2.0
) -> BaselineEstimate:
    """Non-learned velocity of heatmaps ``(2, M, N)`` or ``(B, 2, M, N)`` (see module doc).

    One heatmap (the flight path) goes through the compiled :func:`kernels.baseline_fit`; a
    batch (evaluation) through the numpy expressions below, which define the result.
    """
    if np.shape(heatmaps) == (2, axes.v_r_m_s.size, axes.theta_rad.size):
        fit = np.empty((2, 4))
        kernels.baseline_fit(np.asarray(heatmaps, dtype=np.float32), axes.v_r_m_s,
                             axes.sin_theta, axes.cos_theta,
                             sharpness * axes.log_span, fit)
        return BaselineEstimate(velocity=(-fit[:, 0]).astype(np.float32),
                                v_z=fit[:, 1].mean(keepdims=True).astype(np.float32)[0],
                                contrast=fit[:, 2].max(keepdims=True).astype(np.float32)[0],
                                residual=fit[:, 3].astype(np.float32))
    h = np.asarray(heatmaps, dtype=np.float64)
    single = h.ndim == 3
    if single:
        h = h[None]
    if h.ndim != 4 or h.shape[1] != 2:
        raise ValueError(f"heatmaps must be (2, M, N) or (B, 2, M, N), got {h.shape}")
    m, n = h.shape[2:]
    if (m, n) != (axes.v_r_m_s.size, axes.theta_rad.size):
        raise ValueError(
            f"heatmap {m} x {n} does not match the axes "
            f"{axes.v_r_m_s.size} x {axes.theta_rad.size}"
        )
    flat = h.reshape(*h.shape[:2], -1)
    peak = np.max(flat, axis=-1)
    contrast = peak - np.median(flat, axis=-1)
    # Linear power ** sharpness, relative to each map's peak (no overflow), minus the floor.
    p = np.exp(sharpness * axes.log_span * (h - peak[..., None, None]))
    p_floor = np.median(p.reshape(*p.shape[:2], -1), axis=-1)[..., None, None]
    w = np.clip(p - p_floor, 0.0, None)  # (B, 2, M, N)
    col_w = w.sum(axis=2)  # (B, 2, N)
    safe = np.where(col_w > 0, col_w, 1.0)
    ridge = np.einsum("bcmn,m->bcn", w, axes.v_r_m_s) / safe  # centroid v_r per column

    s, c = np.sin(axes.theta_rad), np.cos(axes.theta_rad)
    # Weighted normal equations of v_r = a s + b c, per (sample, axis).
    sw, cw = col_w * s, col_w * c
    a11, a12, a22 = (sw * s).sum(-1), (sw * c).sum(-1), (cw * c).sum(-1)
    r1, r2 = (sw * ridge).sum(-1), (cw * ridge).sum(-1)
    det = a11 * a22 - a12 * a12
    ok = det > 1e-12 * np.maximum(a11 * a22, 1e-300)
    det = np.where(ok, det, 1.0)
    a = np.where(ok, (a22 * r1 - a12 * r2) / det, 0.0)
    b = np.where(ok, (a11 * r2 - a12 * r1) / det, 0.0)
    fit = a[..., None] * s + b[..., None] * c
    total = np.where(col_w.sum(-1) > 0, col_w.sum(-1), 1.0)
    residual = np.sqrt((col_w * (ridge - fit) ** 2).sum(-1) / total)

    est = BaselineEstimate(
        velocity=(-a).astype(np.float32),
        v_z=b.mean(axis=1).astype(np.float32),
        contrast=contrast.max(axis=1).astype(np.float32),
        residual=residual.astype(np.float32),
    )
    if single:
        return BaselineEstimate(est.velocity[0], est.v_z[0], est.contrast[0], est.residual[0])
    return est


class QualityConfig(BaseModel):
    """Parameters of the PX4 OPTICAL_FLOW_RAD quality (0 = invalid, 1..255 = fused).

    PX4 reads the quality as a flow noise: EKF2 (``calcOptFlowMeasVar``) takes the standard
    deviation of the flow (rad/s, per axis) as ``N_MIN w + N_MAX (1 - w)`` with
    ``w = (quality - QMIN) / (255 - QMIN)`` clipped to 0..1, where N_MIN / N_MAX / QMIN are
    EKF2_OF_N_MIN / EKF2_OF_N_MAX / EKF2_OF_QMIN (``px4_*`` here: keep them equal to what
    ``batmobility px4 params`` writes). So each estimate predicts its own angular-flow noise
    and sends the quality at which EKF2 assumes that noise (:func:`px4_quality`).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    min_altitude_m: float = Field(default=0.15, ge=0, description="below: quality 0")
    max_altitude_m: float = Field(default=4.0, gt=0, description="above: quality 0")
    contrast_low: float = Field(default=0.05, ge=0, le=1, description="band contrast -> 0")
    contrast_high: float = Field(default=0.30, gt=0, le=1, description="band contrast -> 1")
    agree_tol_m_s: float = Field(default=0.25, gt=0, description="absolute agreement tol")
    agree_tol_rel: float = Field(default=0.25, ge=0, description="relative agreement tol")
    disagree_floor: float = Field(
        default=0.5, gt=0, le=1,
        description="agreement factor at total disagreement (the baseline is weak on smooth "
        "ground, so disagreement doubles the predicted noise but does not zero the quality)",
    )
    ego_noise_scale: float = Field(
        default=1.5, gt=0,
        description="per-axis velocity error / the ego-motion's formal standard error "
        "(1.33-1.57 over 0.4-2 m on training floors, docs/models.md)")
    learned_noise_m_s: float = Field(
        default=0.06, gt=0,
        description="per-axis velocity error of the learned model at full signal and "
        "agreement, m/s (0.047-0.074 over 0.4-2 m on training floors, docs/models.md)")
    px4_noise_min_rad_s: float = Field(default=0.05, ge=0.05,
                                       description="EKF2_OF_N_MIN (PX4 floors it at 0.05)")
    px4_noise_max_rad_s: float = Field(default=0.5, gt=0.05, description="EKF2_OF_N_MAX")
    px4_quality_min: int = Field(default=1, ge=1, le=254, description="EKF2_OF_QMIN")


def px4_quality(noise_rad_s: float, altitude_m: float, config: QualityConfig | None = None
                ) -> int:
    """The quality at which EKF2 assumes a flow noise of ``noise_rad_s`` (per axis, rad/s):
    255 at or below EKF2_OF_N_MIN, EKF2_OF_QMIN at or above EKF2_OF_N_MAX, linear between (the
    inverse of PX4's ``calcOptFlowMeasVar``); 0 (invalid) outside the altitude limits or for a
    noise that is not finite."""
    cfg = config or QualityConfig()
    if not (math.isfinite(altitude_m) and cfg.min_altitude_m <= altitude_m <= cfg.max_altitude_m):
        return 0
    if not math.isfinite(noise_rad_s):
        return 0
    lo, hi, qmin = cfg.px4_noise_min_rad_s, cfg.px4_noise_max_rad_s, cfg.px4_quality_min
    w = min(max((hi - noise_rad_s) / (hi - lo), 0.0), 1.0)
    return round(qmin + (255 - qmin) * w)


def learned_noise(model_velocity: tuple[float, float] | np.ndarray, baseline: BaselineEstimate,
                  config: QualityConfig | None = None) -> float:
    """Predicted per-axis velocity noise (m/s) of one learned estimate, inf when it carries
    no signal: ``learned_noise_m_s / (signal x agreement)``. Signal ramps the heatmap band
    contrast from ``contrast_low`` (0) to ``contrast_high`` (1); agreement with the physics
    baseline is 1 when the velocity difference is well inside ``agree_tol_m_s + agree_tol_rel
    * |v|``, falling smoothly to ``disagree_floor``."""
    cfg = config or QualityConfig()
    v = np.asarray(model_velocity, dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(v)):
        return math.inf
    span = max(cfg.contrast_high - cfg.contrast_low, 1e-9)
    signal = min(max((float(baseline.contrast) - cfg.contrast_low) / span, 0.0), 1.0)
    if signal <= 0.0:
        return math.inf
    diff = float(np.linalg.norm(v - np.asarray(baseline.velocity, dtype=np.float64)))
    tol = cfg.agree_tol_m_s + cfg.agree_tol_rel * float(np.linalg.norm(v))
    agree = cfg.disagree_floor + (1.0 - cfg.disagree_floor) * math.exp(-((diff / tol) ** 2))
    return cfg.learned_noise_m_s / (signal * agree)


def flow_quality(
    model_velocity: tuple[float, float] | np.ndarray,
    baseline: BaselineEstimate,
    altitude_m: float,
    config: QualityConfig | None = None,
) -> int:
    """Quality 0..255 of one learned flow estimate for PX4 (:func:`px4_quality`): its
    predicted angular-flow noise :func:`learned_noise` / altitude (rad/s); 0 without signal."""
    cfg = config or QualityConfig()
    noise = learned_noise(model_velocity, baseline, cfg)
    if not (math.isfinite(altitude_m) and altitude_m > 0.0 and math.isfinite(noise)):
        return 0
    return px4_quality(noise / altitude_m, altitude_m, cfg)


def fuse(ego_v: tuple[float, float], ego_noise_m_s: float, model_v: tuple[float, float],
         model_noise_m_s: float) -> tuple[tuple[float, float], float]:
    """Inverse-variance combination of the ego-motion and the learned velocity (per axis,
    m/s) by their predicted noises (m/s): (velocity, its predicted noise). A non-finite
    model noise leaves the ego-motion alone."""
    if not math.isfinite(model_noise_m_s) or model_noise_m_s <= 0.0:
        return ego_v, ego_noise_m_s
    we, wm = 1.0 / ego_noise_m_s ** 2, 1.0 / model_noise_m_s ** 2
    v = ((we * ego_v[0] + wm * model_v[0]) / (we + wm), (we * ego_v[1] + wm * model_v[1])
         / (we + wm))
    return v, 1.0 / math.sqrt(we + wm)


def ego_quality(sigma_m_s: float, altitude_m: float, config: QualityConfig | None = None) -> int:
    """Quality 1..255 of a valid Doppler ego-motion estimate (0 outside the altitude limits):
    its predicted angular-flow noise ``ego_noise_scale x sigma / altitude`` (rad/s), from the
    fit's own standard error ``sigma_m_s`` (:mod:`onboard_agent.dsp.ego_motion`)."""
    cfg = config or QualityConfig()
    if not (math.isfinite(altitude_m) and altitude_m > 0.0 and math.isfinite(sigma_m_s)):
        return 0
    return px4_quality(cfg.ego_noise_scale * sigma_m_s / altitude_m, altitude_m, cfg)
