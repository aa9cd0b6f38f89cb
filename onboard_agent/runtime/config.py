"""The agent's one validated configuration (``configs/agent.toml``).

Every table maps to a typed model owned by the module that uses it: ``[mavlink]`` is
:class:`~onboard_agent.flight.link.LinkConfig`, ``[mount]``
:class:`~onboard_agent.flight.flow.FlowMount`, ``[limits]``
:class:`~onboard_agent.flight.offboard.SetpointLimits`, ``[avoidance]``
:class:`~onboard_agent.flight.avoidance.AvoidanceConfig`, ``[failsafe]``
:class:`~onboard_agent.flight.failsafe.FailsafeConfig`, ``[quality]``
:class:`~onboard_agent.dsp.flow_quality.QualityConfig`, ``[profile_auto]``
:class:`~onboard_agent.runtime.profile_policy.AutoProfileConfig`. Unknown keys are errors.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard_agent.dsp.flow_quality import QualityConfig
from onboard_agent.errors import ConfigError
from onboard_agent.flight.avoidance import AvoidanceConfig
from onboard_agent.flight.failsafe import FailsafeConfig
from onboard_agent.flight.flow import FlowMount
from onboard_agent.flight.link import LinkConfig
from onboard_agent.flight.offboard import SetpointLimits
from onboard_agent.runtime.profile_policy import AutoProfileConfig
from onboard_agent.tomlio import load_model, read_toml


class SourcesConfig(BaseModel):
    """Radar sources as URLs (``dca1000://``, ``replay://``, ``sim://``).

    The agent sets ``profile`` and ``role`` on ``sim://`` and ``dca1000://`` URLs itself
    (they follow live profile switches); a ``replay://`` capture must match the profile.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    down: str = Field(min_length=1, description="downward radar source URL")
    front: str | None = Field(default=None, description="forward radar source URL (optional)")


class GroundStationConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    url: str | None = Field(default=None, description="ws://host:port/api/agent, None = none")
    token_env: str = Field(
        default="BATMOBILITY_AGENT_TOKEN", description="env var with this vehicle's key"
    )
    token: str | None = Field(default=None, description="this vehicle's key (prefer token_env)")

    def resolved_token(self) -> str:
        token = self.token or os.environ.get(self.token_env, "")
        if self.url and not token:
            raise ConfigError(
                f"groundstation: url is set but no token (set {self.token_env} or token)"
            )
        if self.url and not 16 <= len(token) <= 256:
            raise ConfigError(
                f"groundstation token: {len(token)} characters, must be 16..256 (this vehicle's "
                "key, printed by `batmobility vehicles enrol <vehicle_id>` at the station)"
            )
        return token


class TelemetryRates(BaseModel):
    """Telemetry rate limits per stream (Hz); a stream above its rate is thinned."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    flow_hz: float = Field(default=50.0, gt=0, le=200)
    heatmap_hz: float = Field(default=10.0, gt=0, le=100)
    obstacles_hz: float = Field(default=20.0, gt=0, le=200)
    state_hz: float = Field(default=5.0, gt=0, le=50, description="state, pose, counters")
    timings_hz: float = Field(default=5.0, gt=0, le=100)


class RecordingConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    dir: Path = Field(default=Path("recordings"), description="where sessions are written")
    on_start: bool = Field(default=False, description="record from the start")
    queue_frames: int = Field(default=64, ge=4, le=4096, description="bounded memory")


class AgentConfig(BaseModel):
    """Everything the onboard agent needs."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    vehicle_id: str = Field(default="bat1", pattern=r"^[A-Za-z0-9_.-]{1,40}$")
    profile: str = Field(default="40hz", description="starting profile (name or .toml path)")
    preload_profiles: list[str] = Field(
        default_factory=lambda: ["15hz", "30hz", "40hz", "50hz"],
        description="profiles whose models are loaded at start, for instant switching",
    )
    models_dir: Path | None = Field(default=None, description="flow_<profile>.onnx, collision")
    sources: SourcesConfig
    mavlink: LinkConfig = Field(default_factory=LinkConfig)
    mount: FlowMount = Field(default_factory=FlowMount)
    limits: SetpointLimits = Field(default_factory=SetpointLimits)
    max_mission_s: float = Field(default=600.0, gt=0, le=3600, description="mission cap, s")
    avoidance: AvoidanceConfig = Field(default_factory=AvoidanceConfig)
    failsafe: FailsafeConfig = Field(default_factory=FailsafeConfig)
    quality: QualityConfig = Field(default_factory=QualityConfig)
    profile_auto: AutoProfileConfig = Field(default_factory=AutoProfileConfig)
    groundstation: GroundStationConfig = Field(default_factory=GroundStationConfig)
    telemetry: TelemetryRates = Field(default_factory=TelemetryRates)
    recording: RecordingConfig = Field(default_factory=RecordingConfig)
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    @model_validator(mode="after")
    def _check(self) -> AgentConfig:
        if self.profile not in self.preload_profiles and not self.profile.endswith(".toml"):
            self.preload_profiles = [*self.preload_profiles, self.profile]
        return self


def load_agent_config(path: Path) -> AgentConfig:
    """Read and validate an agent TOML; errors name the file and the field."""
    return load_model(AgentConfig, read_toml(path), str(path))
