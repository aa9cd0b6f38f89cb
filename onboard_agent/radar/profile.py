"""Update-rate profiles: the paper's Table 1 rows plus the chirp design of both radars.

A profile TOML (``configs/profiles/<name>.toml``) has the top-level keys ``name``,
``update_rate_hz`` and ``model``, a ``[flow]`` table (preprocessing of the downward radar:
integration time, angle grid, range subsampling K, heatmap size M x N), an ``[obstacle]``
table (Capon grid of the forward radar) and ``[down]`` / ``[front]`` tables with the chirp of
each radar (:class:`RadarConfig` fields). The frame period is ``1 / update_rate_hz``; the
number of loops per frame is derived ("frames back to back": as many loops as fit with the
board's minimum inter-frame gap) unless a radar table sets ``loops_per_frame``.

Heatmaps are M rows (doppler) x N columns (angle); the doppler-angle FIFO holds the newest
``fifo_loops`` loops, i.e. T_int worth of chirp loops rounded to whole loops.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt, model_validator

from onboard_agent.errors import ConfigError
from onboard_agent.names import NAME_PATTERN, is_name
from onboard_agent.paths import PROFILES, flow_model_file
from onboard_agent.radar.boards import load_board
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.tomlio import load_model, read_toml

FlowModel = Literal["resnet18", "mini", "micro", "nano"]
VelocitySource = Literal["gated", "fused", "learned"]
"""What the downward pipeline sends (``flow.velocity``, docs/profiles.md)."""
FLOW_MODELS: tuple[str, ...] = ("resnet18", "mini", "micro", "nano")
# The smallest heatmap side each architecture accepts: the stem and stages halve the input
# (stride 2 conv, max-pool, then one stride-2 stage each after the first).
MIN_HEATMAP_SIDE: dict[str, int] = {"nano": 4, "micro": 8, "mini": 16, "resnet18": 16}
MAX_FLOW_DELAY_MS = 200.0
"""The most flow delay PX4's EKF2 compensates at its default delayed horizon (EKF2_DELAY_MAX),
ms: EKF2 places a learned sample at arrival - EKF2_OF_DELAY - T_int / 2 (docs/px4.md), which
must lie inside the horizon; with up to one frame of latency this bounds T_int."""
ROLES: tuple[str, ...] = ("down", "front")


class FlowPreprocessing(BaseModel):
    """Doppler-angle heatmap parameters (the paper's Algorithm 1, Table 1)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    integration_time_ms: float = Field(gt=0, le=2000, description="T_int, ms")
    theta_res_deg: float = Field(gt=0, le=30, description="angle grid step, deg")
    theta_max_deg: float = Field(gt=0, le=90, description="angle grid half-width, deg")
    range_subsample: int = Field(ge=1, le=64, description="K: keep every K-th fast-time sample")
    heatmap_rows: int = Field(ge=1, le=256, description="M: doppler rows after resize")
    heatmap_cols: int = Field(ge=1, le=256, description="N: angle columns after resize")
    log_power_range: tuple[StrictFloat, StrictFloat] = Field(
        default=(10.0, 25.0), strict=False,
        description="ln-power window mapped to [0, 1] (where the frame's noise floor is the "
        "reference's, see level)",
    )
    level: Literal["noise", "fixed"] = Field(
        default="noise",
        description="'noise' = the window moves with each frame's own noise floor, so the "
        "heatmap does not depend on the absolute signal level (dsp/level.py); 'fixed' = the "
        "paper's fixed window",
    )
    doppler_span_m_s: tuple[StrictFloat, StrictFloat] | None = Field(
        default=None, strict=False,
        description="radial velocity span [low, high) of the M rows, m/s; None: the FIFO's "
        "own doppler axis (+-v_max), area-resized",
    )
    velocity: VelocitySource = Field(
        default="gated",
        description="velocity sent to PX4: 'gated' = the Doppler ego-motion (physics) of each "
        "frame whenever it is valid, the learned model otherwise; 'fused' = both, weighted "
        "by their predicted noise where the ego-motion is valid; 'learned' = the paper's "
        "heatmap network alone (for comparison)",
    )

    @model_validator(mode="after")
    def _check(self) -> FlowPreprocessing:
        ratio = self.theta_max_deg / self.theta_res_deg
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"theta_max_deg {self.theta_max_deg:g} is not a whole number of "
                f"theta_res_deg {self.theta_res_deg:g} steps"
            )
        lo, hi = self.log_power_range
        if not lo < hi:
            raise ValueError(f"log_power_range [{lo:g}, {hi:g}] must be increasing")
        if self.doppler_span_m_s is not None and not (
                self.doppler_span_m_s[0] < self.doppler_span_m_s[1]):
            raise ValueError(f"doppler_span_m_s {list(self.doppler_span_m_s)} must be increasing")
        return self

    @property
    def num_angles(self) -> int:
        """Angles on the grid -theta_max..theta_max inclusive."""
        return 2 * round(self.theta_max_deg / self.theta_res_deg) + 1


class ObstaclePreprocessing(BaseModel):
    """Capon (MVDR) range-angle parameters of the forward radar (architecture.md 4.2)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    angle_max_deg: float = Field(default=45.0, gt=0, le=90)
    angle_res_deg: float = Field(default=1.0, gt=0, le=10)
    diagonal_loading: float = Field(
        default=0.01, ge=0, le=1, description="kappa: R + kappa tr(R)/M I"
    )
    level: Literal["noise", "fixed"] = Field(
        default="noise",
        description="'noise' = the Capon map is moved so its noise floor sits at the "
        "reference's (dsp/level.py: the collision decisions do not depend on the absolute "
        "signal level); 'fixed' = the map as computed (plus log_power_offset)",
    )
    max_range_m: float = Field(default=3.0, gt=0, le=20, description="range bins kept, m")
    obstacle_range_m: float = Field(default=1.0, gt=0, description="'present' within this, m")
    range_rows: tuple[StrictFloat, StrictFloat, StrictInt] | None = Field(
        default=None, strict=False,
        description="(first row's range m, row spacing m, rows) of the map when it is resampled "
        "onto a serving model's range grid; None: the radar's own range bins",
    )
    log_power_offset: float = Field(
        default=0.0, description="added to the Capon ln-power map (a served cfg's level), ln"
    )

    @property
    def num_angles(self) -> int:
        return 2 * round(self.angle_max_deg / self.angle_res_deg) + 1


class Profile(BaseModel):
    """A complete update-rate profile: both radars, preprocessing and the flow model."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    name: str = Field(pattern=NAME_PATTERN, description="the profile's name (names.py rule)")
    description: str = ""
    update_rate_hz: float = Field(gt=0, le=200, description="f_flow: frames per second")
    model: FlowModel
    model_profile: str | None = Field(
        default=None,
        description="shipped profile whose flow model (and heatmap grid) serves this one; "
        "None: this profile's own models/flow_<name>.onnx",
    )
    flow: FlowPreprocessing
    obstacle: ObstaclePreprocessing = Field(default_factory=ObstaclePreprocessing)
    down: RadarConfig
    front: RadarConfig

    @model_validator(mode="before")
    @classmethod
    def _fill_frames(cls, data: Any) -> Any:
        """Set each radar's frame period from the update rate and derive loops per frame."""
        if not isinstance(data, dict):
            return data
        rate = data.get("update_rate_hz")
        if not isinstance(rate, int | float) or rate <= 0:
            return data
        period_ms = 1000.0 / rate
        out = dict(data)
        for role in ROLES:
            radar = out.get(role)
            if not isinstance(radar, dict):
                continue
            radar = dict(radar)
            radar.setdefault("frame_period_ms", period_ms)
            if "loops_per_frame" not in radar:
                radar["loops_per_frame"] = _back_to_back_loops(radar, period_ms)
            out[role] = radar
        return out

    # ---- derived ------------------------------------------------------------------------
    @property
    def frame_period_ms(self) -> float:
        return 1000.0 / self.update_rate_hz

    @property
    def fifo_loops(self) -> int:
        """Loops the chirp FIFO holds: T_int / (frame period / loops per frame), rounded."""
        spacing_ms = self.down.frame_period_ms / self.down.loops_per_frame
        return max(1, round(self.flow.integration_time_ms / spacing_ms))

    @property
    def realised_integration_ms(self) -> float:
        """Time spanned by the FIFO's loops, counting inter-frame gaps (ms)."""
        return self.fifo_loops * self.down.frame_period_ms / self.down.loops_per_frame

    @property
    def fifo_v_res_m_s(self) -> float:
        """Doppler resolution of the full FIFO, lambda / (2 N_fifo T_loop) (m/s)."""
        return self.down.wavelength_m / (2.0 * self.fifo_loops * self.down.loop_time_us * 1e-6)

    @property
    def subsampled_samples(self) -> int:
        """Fast-time samples kept after subsampling by K (samples 0, K, 2K, ...)."""
        return math.ceil(self.down.samples / self.flow.range_subsample)

    @property
    def range_span_ms(self) -> float:
        """The chirp span (ms) PX4's EKF2_RNG_DELAY is set for: the longest downward frame of
        the shipped profiles (15 Hz: 66 ms), or this profile's own when longer, so that one
        range delay fits every profile the agent may switch to in flight (flight/params.py,
        ``range_hold_s``)."""
        return max(_longest_shipped_chirps_ms(), self.down.active_time_ms)

    def with_velocity(self, velocity: VelocitySource) -> Profile:
        """This profile with ``flow.velocity`` set (what the downward pipeline sends)."""
        return self.model_copy(update={"flow": self.flow.model_copy(update={"velocity": velocity})})

    @property
    def heatmap_shape(self) -> tuple[int, int, int]:
        """Flow model input: (2 channels X/Y, M doppler rows, N angle columns)."""
        return (2, self.flow.heatmap_rows, self.flow.heatmap_cols)

    @property
    def model_path(self) -> Path:
        return self.model_file()

    def model_file(self, models_dir: Path | None = None) -> Path:
        """The flow model file serving this profile: its ``model_profile``'s (a profile made
        from a cfg) or its own, in ``models_dir`` (default ``models/``)."""
        return flow_model_file(self.model_profile or self.name, models_dir)

    def doppler_row_edges_m_s(self) -> np.ndarray:
        """Radial velocity edges of the M heatmap rows (m/s, M + 1 values, ascending).

        Default: the FIFO's centred bins ``(d - N//2) dv`` (each ``dv`` wide) spread evenly
        over the M rows (the area resize); with ``flow.doppler_span_m_s``, that span."""
        span = self.flow.doppler_span_m_s
        if span is None:
            n, dv = self.fifo_loops, self.fifo_v_res_m_s
            span = ((-(n // 2) - 0.5) * dv, (n - n // 2 - 0.5) * dv)
        return np.linspace(span[0], span[1], self.flow.heatmap_rows + 1)

    def front_rows_m(self) -> np.ndarray:
        """Ranges (m) of the Capon map's rows: the front radar's bins ``k dr - bias`` up to
        ``obstacle.max_range_m``, or ``obstacle.range_rows`` (a served cfg on its model's
        grid)."""
        if self.obstacle.range_rows is not None:
            first, step, n = self.obstacle.range_rows
            return first + np.arange(n) * step
        front = self.front
        dr, bias = front.range_resolution_m, front.range_bias_m
        n = math.floor((self.obstacle.max_range_m + bias) / dr + 1e-9) + 1
        return np.arange(min(front.samples, n)) * dr - bias

    def radar(self, role: str) -> RadarConfig:
        if role not in ROLES:
            raise ConfigError(f"radar role {role!r}: must be one of {', '.join(ROLES)}")
        return self.down if role == "down" else self.front

    def derived(self) -> dict[str, float]:
        """Profile-level derived quantities (both radars' come from RadarConfig.derived)."""
        return {
            "frame_period_ms": self.frame_period_ms,
            "fifo_loops": float(self.fifo_loops),
            "realised_integration_ms": self.realised_integration_ms,
            "fifo_v_res_m_s": self.fifo_v_res_m_s,
            "num_angles": float(self.flow.num_angles),
            "subsampled_samples": float(self.subsampled_samples),
        }

    def problems(self) -> list[str]:
        """Every limit or inconsistency, one message each (empty = valid)."""
        p = [f"down.{m}" for m in self.down.problems()]
        p += [f"front.{m}" for m in self.front.problems()]
        if load_board(self.down.board).num_tx < 3 or self.down.num_virtual != 12:
            p.append(
                f"down: the doppler-angle layout needs 12 virtual channels (3 TX x 4 RX), "
                f"got {self.down.num_tx} TX x {self.down.num_rx} RX on {self.down.board}"
            )
        if self.front.num_virtual != 8:
            p.append(
                f"front: the Capon array needs 8 virtual channels (2 TX x 4 RX), got "
                f"{self.front.num_tx} TX x {self.front.num_rx} RX on {self.front.board}"
            )
        for role in ROLES:
            r = self.radar(role)
            if abs(r.frame_period_ms - self.frame_period_ms) > 1e-6:
                p.append(
                    f"{role}.frame_period_ms: {r.frame_period_ms:g} ms does not match the "
                    f"update rate {self.update_rate_hz:g} Hz ({self.frame_period_ms:g} ms)"
                )
        t_int = self.flow.integration_time_ms
        if t_int < self.frame_period_ms - 1e-9:
            p.append(
                f"flow.integration_time_ms: {t_int:g} ms is shorter than one "
                f"{self.frame_period_ms:g} ms frame; T_int must span at least one whole frame"
            )
        delay = t_int / 2 + self.frame_period_ms
        if delay > MAX_FLOW_DELAY_MS:
            most = 2 * (MAX_FLOW_DELAY_MS - self.frame_period_ms)
            p.append(
                f"flow.integration_time_ms: {t_int:g} ms puts the middle of the doppler window "
                f"{delay:.0f} ms (T_int / 2 + one {self.frame_period_ms:.3g} ms frame) behind the "
                f"update, more than the {MAX_FLOW_DELAY_MS:g} ms of flow delay PX4's EKF2 can "
                f"compensate (EKF2_DELAY_MAX's default); at {self.update_rate_hz:g} Hz T_int may "
                f"be at most {most:.0f} ms"
            )
        rows, cols = self.flow.heatmap_rows, self.flow.heatmap_cols
        if rows > self.fifo_loops:
            p.append(
                f"flow.heatmap_rows: M = {rows} exceeds the {self.fifo_loops} doppler bins of "
                f"the FIFO"
            )
        side = MIN_HEATMAP_SIDE[self.model]
        if min(rows, cols) < side:
            p.append(
                f"flow.heatmap_rows/cols: {rows} x {cols} is smaller than the {side} x {side} "
                f"input model {self.model!r} needs"
            )
        if self.flow.range_subsample > self.down.samples:
            p.append(
                f"flow.range_subsample: K = {self.flow.range_subsample} exceeds the "
                f"{self.down.samples} ADC samples"
            )
        if self.obstacle.max_range_m > self.front.max_range_m:
            p.append(
                f"obstacle.max_range_m: {self.obstacle.max_range_m:g} m exceeds the front "
                f"radar's max range {self.front.max_range_m:.2f} m"
            )
        return p

    def check(self, source: str | None = None) -> Profile:
        """Raise :class:`ConfigError` listing every problem; return self when valid."""
        p = self.problems()
        if p:
            raise ConfigError(p, source or f"profile {self.name}")
        return self

    def to_toml_dict(self) -> dict[str, Any]:
        """The profile as TOML data, with the derived frame fields and unset (None) optional
        fields left out (TOML has no null)."""
        data = self.model_dump(mode="json", exclude_none=True)
        for role in ROLES:
            data[role].pop("frame_period_ms", None)
        return data


def _back_to_back_loops(radar: dict[str, Any], period_ms: float) -> int:
    """As many loops as fit in one frame with the board's minimum inter-frame gap."""
    try:
        tc = float(radar["idle_us"]) + float(radar["ramp_end_us"])
        n_tx = len(radar["tx_order"])
        gap_us = load_board(str(radar["board"])).min_interframe_us
    except (KeyError, TypeError, ValueError, ConfigError):
        return 1  # let field validation report what is missing
    if tc <= 0 or n_tx == 0:
        return 1
    return max(1, math.floor((period_ms * 1000.0 - gap_us) / (n_tx * tc)))


def available_profiles() -> list[str]:
    """Shipped profile names, ordered by update rate."""
    names = [p.stem for p in PROFILES.glob("*.toml") if is_name(p.stem)]
    return sorted(names, key=lambda n: (len(n), n))


def profile_from_dict(data: dict[str, Any], source: str) -> Profile:
    """Validate profile data (fields, then board limits); errors name ``source``."""
    return load_model(Profile, data, source).check(source)


def shipped_profile(name: str) -> Profile:
    """A shipped profile, looked up by name in :func:`available_profiles` only.

    For names that come from files, commands or requests (capture.toml, a station's
    profile_switch): an absolute, ``..`` or ``.toml`` name is unknown, never a path.
    """
    if name not in available_profiles():
        raise ConfigError(
            f"unknown profile {str(name)[:80]!r}; known profiles: {', '.join(available_profiles())}"
        )
    path = PROFILES / f"{name}.toml"
    return profile_from_dict(read_toml(path), str(path))


def profile_name(ref: str | None) -> str | None:
    """The name a profile reference stands for, as capture.toml records it: a name as is, a
    ``.toml`` path by its file name's stem (when that is a valid name), else None."""
    if ref is None or (is_name(ref) and not ref.endswith(".toml")):
        return ref
    stem = Path(ref).stem
    return stem if is_name(stem) else None


@functools.cache
def _longest_shipped_chirps_ms() -> float:
    return max(load_profile(n).down.active_time_ms for n in available_profiles())


def load_profile(name_or_path: str | Path) -> Profile:
    """A shipped profile by name (``40hz``), or the operator's own profile TOML by path (a
    ``Path``, or a command-line string ending in ``.toml``), validated."""
    if isinstance(name_or_path, str) and not name_or_path.endswith(".toml"):
        return shipped_profile(name_or_path)
    path = Path(name_or_path)
    return profile_from_dict(read_toml(path), str(path))
