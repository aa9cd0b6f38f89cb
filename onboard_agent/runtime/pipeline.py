"""The per-frame perception pipelines: exactly the code the agent runs in flight.

:class:`DownwardPipeline`: RadarFrame -> chirp FIFO + DSP (heatmaps, altitude) -> the frame's
Doppler ego-motion (the physics estimator, :mod:`onboard_agent.dsp.ego_motion`), which with
the profile's ``flow.velocity = "gated"`` (the default) is the velocity and quality whenever
it is valid; otherwise (or with "learned") the flow model (onnxruntime) with the physics
baseline and flow quality; with "fused" both run and a valid ego-motion is combined with the
model by their predicted noises (:func:`~onboard_agent.dsp.flow_quality.fuse`); stage
"inference" times whichever ran -> :class:`DownUpdate`
(velocity in the array frame of architecture.md 4.1, angular flow = v / altitude, quality
0..255 as sent to
PX4). :class:`ForwardPipeline`: RadarFrame -> Capon range-angle map -> sector crops ->
collision model -> :class:`FrontUpdate` (p_left, p_center, p_right). ``batmobility replay``
and the agent runtime both use these classes; neither raises on bad frames: an update that
cannot be trusted has ``valid`` False, quality 0 and a ``reason``.

Stage times are ``time.perf_counter()`` seconds, so ``t_sent - t_frame`` is the end-to-end
latency from frame complete to MAVLink sent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from onboard_agent.dsp.capon import RETURNS_MARGIN_M, CaponProcessor
from onboard_agent.dsp.ego_motion import EgoMotionEstimator
from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.dsp.flow_quality import (
    HeatmapAxes,
    QualityConfig,
    baseline_velocity,
    ego_quality,
    flow_quality,
    fuse,
    learned_noise,
)
from onboard_agent.errors import ConfigError
from onboard_agent.inference import CollisionModel, FlowModel
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import RadarFrame
from onboard_agent.radar.health import InputHealth
from onboard_agent.radar.profile import Profile
from onboard_agent.radar.resolution import field_differences
from onboard_agent.radar.source import RadarSource
from onboard_agent.sectors import RETURNS_NEAR_M


def single_threaded_blas() -> None:
    """Limit numpy's BLAS to one thread for the whole process.

    The pipelines' matrices are small: BLAS worker threads only add hand-offs, and on a
    busy 2-core computer their spin-waits made a 0.3 ms downward update take 60 ms (measured).
    Parallelism comes from the pipelines' own threads instead.
    """
    threadpool_limits(limits=1, user_api="blas")


@dataclass(frozen=True)
class DownUpdate:
    """One downward update. Velocities m/s (array frame), flow rad/s, altitude m.

    ``vx, vy`` are NaN when the update has no estimate (FIFO filling, bad frame); the flow is
    NaN as well when the altitude is not valid. NaN reaches PX4 as quality 0 and zero flow.
    """

    frame: int
    t: float  # end of the newest frame's last chirp, s from the start of frame 0
    vx: float
    vy: float
    flow_x: float
    flow_y: float
    altitude: float
    quality: int
    valid: bool
    reason: str
    heatmap: np.ndarray | None  # (2, M, N) in [0, 1], owned by this update
    baseline: tuple[float, float] | None = None  # physics-baseline velocity, m/s
    stages: dict[str, float] = field(default_factory=dict)  # perf_counter seconds
    health: str = ""  # input-health failure (onboard_agent.radar.health), "" when healthy
    source: str = ""  # which estimate vx, vy are: "ego-motion", "model" or "fused" ("" if none)
    window_s: float = 0.0  # span of the chirps vx, vy average, ending at ``t`` (s); see below

    # ``window_s`` is what the agent declares to PX4 as OPTICAL_FLOW_RAD.integration_time_us:
    # EKF2 places a sample at arrival - EKF2_OF_DELAY - integration / 2, so with the delay set
    # to the latency from the last chirp to PX4 (flight/params.py) it lands on the middle of
    # the chirps the velocity came from: one frame for the ego-motion, the FIFO for the model.


@dataclass(frozen=True)
class FrontUpdate:
    """One forward update: obstacle probability per sector (architecture.md 4.2)."""

    frame: int
    t: float
    p_left: float
    p_center: float
    p_right: float
    valid: bool
    reason: str
    power: np.ndarray | None  # Capon ln-power map (ranges, angles), owned by this update
    stages: dict[str, float] = field(default_factory=dict)
    returns: tuple[np.ndarray, ...] = ()  # per sector (K, 2) forward, right m (CaponProcessor)
    health: str = ""  # input-health failure (onboard_agent.radar.health), "" when healthy

    @property
    def probabilities(self) -> tuple[float, float, float]:
        return (self.p_left, self.p_center, self.p_right)


NAN = math.nan
# RadarConfig fields that change the samples' meaning for the DSP; a stream must match the
# profile in these. Calibration, gains and frame counts may differ (the stream's own apply).
DSP_FIELDS: tuple[str, ...] = (
    "board", "start_freq_ghz", "idle_us", "adc_start_us", "ramp_end_us", "slope_mhz_us",
    "samples", "sample_rate_ksps", "tx_order", "rx_mask", "adc_format", "loops_per_frame",
    "frame_period_ms",
)


def stream_mismatch(profile: Profile, role: str, stream: RadarConfig) -> list[str]:
    """Fields in which a radar stream differs from the profile's radar (empty = usable),
    compared at TI's resolution (:mod:`onboard_agent.radar.resolution`)."""
    return field_differences(profile.radar(role), stream, DSP_FIELDS, "stream",
                             f"profile {profile.name}")


def check_stream(src: RadarSource, profile: Profile, role: str) -> None:
    """Close ``src`` and raise a ConfigError naming each way its stream breaks ``profile``."""
    problems = stream_mismatch(profile, role, src.radar)
    if problems:
        src.close()
        raise ConfigError([f"{role} source {src.url!r}: {p}" for p in problems])


def adopt_stream(profile: Profile, role: str, stream: RadarConfig) -> Profile:
    """The profile with the stream's radar (its calibration and range bias) for ``role``.

    Raises :class:`ConfigError` naming every field in which the stream does not match.
    """
    problems = stream_mismatch(profile, role, stream)
    if problems:
        raise ConfigError(
            [f"{role} radar does not follow profile {profile.name}: {p}" for p in problems]
        )
    radar = stream.model_copy(update={"required_range_m": profile.radar(role).required_range_m})
    return profile.model_copy(update={role: radar})


def _invalid_down(frame: RadarFrame, reason: str, altitude: float, window_s: float,
                  stages: dict[str, float], health: str = "") -> DownUpdate:
    return DownUpdate(frame.index, frame.t_end_s, NAN, NAN, NAN, NAN, altitude, 0, False,
                      reason, None, None, stages, health, window_s=window_s)


class DownwardPipeline:
    """Downward radar frames -> velocity, flow, altitude and quality for one profile."""

    def __init__(self, profile: Profile, model: FlowModel,
                 quality: QualityConfig | None = None) -> None:
        if model.input_shape != profile.heatmap_shape:
            raise ValueError(
                f"flow model input {model.input_shape} does not match profile "
                f"{profile.name} heatmaps {profile.heatmap_shape}"
            )
        self.profile = profile
        self.model = model
        self.dsp = FlowProcessor(profile)
        self.health = InputHealth(profile.down, "down")
        self.axes = HeatmapAxes.from_profile(profile)
        self.quality = quality or QualityConfig()
        self.ego = (EgoMotionEstimator(profile.down) if profile.flow.velocity != "learned"
                    else None)
        self.fused = profile.flow.velocity == "fused"
        self.frame_window_s = profile.down.active_time_ms * 1e-3
        self.fifo_window_s = profile.realised_integration_ms * 1e-3

    def reset(self) -> None:
        """Flush the FIFO: the next update uses only frames that arrive after this call."""
        self.dsp.reset()
        self.health.reset()

    def process(self, frame: RadarFrame, t_frame: float | None = None) -> DownUpdate:
        """Run one frame through the pipeline. ``t_frame``: perf_counter when it completed.
        A frame failing the input-health check is not processed: quality 0, no altitude."""
        stages = {"frame": time.perf_counter() if t_frame is None else t_frame}
        health = self.health.check(frame)
        if not health.ok:
            stages["dsp"] = time.perf_counter()
            return _invalid_down(frame, health.reason, NAN, self.frame_window_s, stages,
                                 health=health.kind)
        hm = self.dsp.update_frame(frame)
        stages["dsp"] = time.perf_counter()
        alt = hm.altitude
        altitude = alt.altitude_m if alt.valid else math.nan
        if not hm.valid or hm.heatmap is None:
            return _invalid_down(frame, hm.reason, altitude, self.frame_window_s, stages)
        heatmap = hm.heatmap  # a fresh array per update (FlowProcessor allocates it)
        ego = self.ego.estimate_frame(frame, altitude if alt.valid else None) if self.ego else None
        base = None
        if ego is not None and ego.valid and not self.fused:  # the physics is sure: no model run
            vx, vy, source, sigma = ego.vx, ego.vy, "ego-motion", ego.sigma_m_s
            window = self.frame_window_s
        else:
            v = self.model.predict(heatmap)
            vx, vy, source, sigma = float(v[0]), float(v[1]), "model", NAN
            window = self.fifo_window_s
            if ego is not None and ego.valid:  # fused: weigh both by their predicted noise
                base = baseline_velocity(heatmap, self.axes)
                ego_noise = self.quality.ego_noise_scale * ego.sigma_m_s
                (vx, vy), noise = fuse((ego.vx, ego.vy), ego_noise, (vx, vy),
                                       learned_noise((vx, vy), base, self.quality))
                source, sigma = "fused", noise / self.quality.ego_noise_scale
                w_ego = (noise / ego_noise) ** 2  # the ego-motion's share of the average
                window = w_ego * self.frame_window_s + (1.0 - w_ego) * self.fifo_window_s
        stages["inference"] = time.perf_counter()
        if not (math.isfinite(vx) and math.isfinite(vy)):
            return _invalid_down(frame, "flow model output is not finite", altitude,
                                 self.fifo_window_s, stages)
        if base is None:  # the fused branch has it already
            base = baseline_velocity(heatmap, self.axes)
        if not alt.valid:
            q, reason = 0, f"altitude: {alt.reason}"
            fx = fy = NAN
        else:
            q = (ego_quality(sigma, altitude, self.quality) if source != "model"
                 else flow_quality((vx, vy), base, altitude, self.quality))
            reason = "" if q > 0 else "flow quality 0"
            fx, fy = vx / altitude, vy / altitude
        stages["quality"] = time.perf_counter()
        bvel = (float(base.velocity[0]), float(base.velocity[1]))
        return DownUpdate(frame.index, frame.t_end_s, vx, vy, fx, fy, altitude, q, q > 0,
                          reason, heatmap, bvel, stages, source=source, window_s=window)


class ForwardPipeline:
    """Forward radar frames -> obstacle probabilities per sector."""

    def __init__(self, profile: Profile, model: CollisionModel) -> None:
        self.profile = profile
        self.model = model
        self.dsp = CaponProcessor(profile)
        self.health = InputHealth(profile.front, "front")
        self.returns_far_m = profile.obstacle.obstacle_range_m + RETURNS_MARGIN_M

    def process(self, frame: RadarFrame, t_frame: float | None = None) -> FrontUpdate:
        """One frame; an unhealthy one gives unknown (NaN, i.e. blocked) sectors."""
        stages = {"frame": time.perf_counter() if t_frame is None else t_frame}
        health = self.health.check(frame)
        if not health.ok:
            stages["dsp"] = time.perf_counter()
            return FrontUpdate(frame.index, frame.t_end_s, NAN, NAN, NAN, False, health.reason,
                               None, stages, health=health.kind)
        ra = self.dsp.update_frame(frame)
        stages["dsp"] = time.perf_counter()
        if not ra.valid or ra.power is None:
            # Unknown (NaN) counts as a blocked vote in avoidance.
            return FrontUpdate(frame.index, frame.t_end_s, NAN, NAN, NAN, False, ra.reason,
                               None, stages)
        p = self.model.probabilities(self.dsp.model_input(ra))
        stages["inference"] = time.perf_counter()
        returns = self.dsp.returns(ra, RETURNS_NEAR_M, self.returns_far_m)
        return FrontUpdate(frame.index, frame.t_end_s, float(p[0]), float(p[1]), float(p[2]),
                           True, "", ra.power, stages, returns)
