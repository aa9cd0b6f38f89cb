"""Ground-station settings: one pydantic Settings class.

Sources, strongest first: explicit arguments (the CLI flags), the settings TOML file
(``--config``), environment variables ``BATMOBILITY_GS_<FIELD>`` (e.g.
``BATMOBILITY_GS_OPERATOR_TOKEN``), then the defaults below. Tokens left unset are generated
at first start and kept in ``<data_dir>/tokens.toml`` (mode 0600).
"""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Any

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from onboard_agent.paths import WEB
from onboard_agent.tomlio import load_model, read_toml


class Settings(BaseSettings):
    """Everything the station needs to start; units in the field descriptions."""

    model_config = SettingsConfigDict(
        env_prefix="BATMOBILITY_GS_", extra="forbid", allow_inf_nan=False
    )

    host: str = Field(default="127.0.0.1", description="HTTP bind address")
    port: int = Field(default=8000, ge=0, le=65535, description="HTTP port (0 = any free)")
    viser: bool = Field(default=True, description="run the viser 3D view")
    viser_port: int = Field(default=8081, ge=0, le=65535, description="viser port (0 = free)")
    data_dir: Path = Field(default=Path("data/groundstation"), description="tokens, recordings")
    web_dir: Path = Field(default=WEB, description="the dashboard's static files")
    operator_token: SecretStr | None = None
    viewer_token: SecretStr | None = None
    cors_origins: list[str] = Field(
        default_factory=list, description="extra browser origins allowed (same origin always is)"
    )
    max_request_bytes: int = Field(default=1 << 20, ge=1024, le=64 << 20)
    browser_queue: int = Field(default=256, ge=1, le=100_000, description="messages per browser")
    streams_per_token: int = Field(
        default=16, ge=1, le=1000, description="browser streams open at once with one token"
    )
    vehicle_expiry_s: float = Field(
        default=3600.0, gt=0, le=30 * 86400, description="a disconnected vehicle is forgotten, s"
    )
    docs: bool = Field(default=False, description="serve Swagger UI at /docs (loads a CDN)")
    certfile: Path | None = Field(default=None, description="TLS certificate (PEM)")
    keyfile: Path | None = Field(default=None, description="TLS private key (PEM)")
    command_timeout_s: float = Field(default=10.0, gt=0, le=300)
    hello_timeout_s: float = Field(default=5.0, gt=0, le=60)

    @model_validator(mode="after")
    def _tls_pair(self) -> Settings:
        if (self.certfile is None) != (self.keyfile is None):
            raise ValueError("certfile and keyfile: give both (TLS) or neither")
        return self

    @property
    def tls(self) -> bool:
        return self.certfile is not None

    def exposure_warning(self) -> str | None:
        """A loud warning when the station listens beyond loopback without TLS."""
        if self.tls or _loopback(self.host):
            return None
        return (
            f"WARNING: listening on {self.host} without TLS: tokens, commands and telemetry "
            "cross the network in clear text and anyone on it can read them. Give --certfile/"
            "--keyfile, or bind 127.0.0.1 and reach the station through an SSH tunnel or VPN."
        )

    @property
    def recordings_dir(self) -> Path:
        return self.data_dir / "recordings"

    @property
    def profiles_dir(self) -> Path:
        """Custom profiles saved from the dashboard."""
        return self.data_dir / "profiles"


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_settings(path: Path | None = None, **overrides: Any) -> Settings:
    """Settings from an optional TOML file plus explicit overrides (None values ignored)."""
    data: dict[str, Any] = read_toml(path) if path is not None else {}
    data.update({k: v for k, v in overrides.items() if v is not None})
    return load_model(Settings, data, str(path or "ground station settings"))
