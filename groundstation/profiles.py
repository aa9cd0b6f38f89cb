"""Profiles the station offers: the shipped ones (``configs/profiles``) plus custom profiles
saved from the dashboard (``<data_dir>/profiles``), with derived quantities and problems.

Validation is :mod:`onboard_agent.radar.profile` itself (field limits, then board limits), so
the station and the agent agree on what a valid profile is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError

from groundstation.files import write_atomic
from onboard_agent.errors import ConfigError
from onboard_agent.inputs import read_text
from onboard_agent.names import NAME_RULE, is_name
from onboard_agent.radar.cfg import cfg_text
from onboard_agent.radar.profile import Profile, available_profiles, load_profile
from onboard_agent.tomlio import read_toml, validation_problems


class ProfileNotFoundError(LookupError):
    pass


def check_profile(data: dict[str, Any]) -> tuple[Profile | None, list[str]]:
    """Validate profile data: the profile (None if fields are invalid) and every problem."""
    try:
        profile = Profile.model_validate(data)
    except ValidationError as exc:
        return None, validation_problems(exc)
    except ConfigError as exc:  # an unknown board name, raised while deriving loops
        return None, exc.problems
    try:
        problems = profile.problems()
    except ConfigError as exc:
        problems = exc.problems
    return profile, problems


def describe(profile: Profile, source: str, problems: list[str]) -> dict[str, Any]:
    """A profile with its derived quantities, problems and the TI .cfg of each radar."""
    out: dict[str, Any] = {
        "name": profile.name,
        "source": source,
        "valid": not problems,
        "problems": problems,
        "profile": profile.to_toml_dict(),
        "derived": {
            "profile": profile.derived(),
            "down": profile.down.derived(),
            "front": profile.front.derived(),
        },
    }
    if not problems:
        out["cfg"] = {"down": cfg_text(profile.down), "front": cfg_text(profile.front)}
    return out


class ProfileStore:
    def __init__(self, custom_dir: Path) -> None:
        self.custom_dir = custom_dir

    def shipped(self) -> list[str]:
        return available_profiles()

    def custom(self) -> list[str]:
        if not self.custom_dir.exists():
            return []
        return sorted(p.stem for p in self.custom_dir.glob("*.toml") if is_name(p.stem))

    def source(self, name: str) -> str:
        if name in self.shipped():
            return "shipped"
        if name in self.custom():
            return "custom"
        known = ", ".join(self.shipped() + self.custom())
        raise ProfileNotFoundError(f"profile {name!r} not found (known: {known})")

    def data(self, name: str) -> dict[str, Any]:
        """The profile's TOML data as stored."""
        if self.source(name) == "shipped":
            return load_profile(name).to_toml_dict()
        path = self.custom_dir / f"{name}.toml"
        read_text(path, "custom profile", ConfigError)  # regular, bounded, UTF-8: no /dev/zero
        return read_toml(path)

    def show(self, name: str) -> dict[str, Any]:
        """The profile described; a custom file that no longer parses is listed as broken."""
        source = self.source(name)
        try:
            data = self.data(name)
        except ConfigError as exc:
            return {"name": name, "source": source, "valid": False, "problems": exc.problems}
        profile, problems = check_profile(data)
        if profile is None:
            return {"name": name, "source": source, "valid": False, "problems": problems}
        return describe(profile, source, problems)

    def save(self, name: str, data: dict[str, Any]) -> dict[str, Any]:
        """Validate and write a custom profile. ValueError names the reason."""
        if not is_name(name):
            raise ValueError(f"profile name {name[:80]!r}: use {NAME_RULE}")
        if name in self.shipped():
            raise ValueError(f"profile {name!r} is shipped and read-only; save under a new name")
        if data.get("name") != name:
            raise ValueError(f"name: {data.get('name')!r} in the body differs from {name!r}")
        profile, problems = check_profile(data)
        if profile is None or problems:
            raise ConfigError(problems, f"profile {name}")
        self.custom_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(self.custom_dir / f"{name}.toml", tomli_w.dumps(profile.to_toml_dict()))
        return describe(profile, "custom", [])

    def delete(self, name: str) -> None:
        if self.source(name) != "custom":
            raise ValueError(f"profile {name!r} is shipped and read-only")
        (self.custom_dir / f"{name}.toml").unlink()
