"""Profiles: list, show (with derived quantities), validate, create/edit, delete, switch, and
the vehicle's adaptive selection (auto on / off / pin)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, HTTPException, Path, status
from pydantic import BaseModel, ConfigDict, Field

from groundstation.api.deps import (
    AUTH_RESPONSES,
    COMMAND_RESPONSES,
    OperatorDep,
    StationDep,
    VehicleId,
    ViewerDep,
    relay,
)
from groundstation.profiles import ProfileNotFoundError, check_profile, describe
from groundstation.vehicles import VehicleUnavailableError
from onboard_agent.errors import ConfigError
from onboard_agent.names import NAME_PATTERN
from onboard_agent.protocol import Ack, ProfileAuto, ProfileEdit, ProfileSwitch

router = APIRouter(tags=["profiles"], responses=AUTH_RESPONSES)
ProfileName = Path(pattern=NAME_PATTERN)
ProfileData = Annotated[dict[str, Any], Body(description="profile tables, as in the TOML file")]
NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "unknown profile"}}


class ProfileSummary(BaseModel):
    name: str
    source: str
    update_rate_hz: float | None
    model: str | None
    valid: bool


class Validation(BaseModel):
    valid: bool
    problems: list[str]
    derived: dict[str, dict[str, float]] | None = None


class SwitchRequest(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
    profile: str = Field(pattern=NAME_PATTERN, description="shipped or custom profile name")


class AutoRequest(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
    mode: Literal["on", "off", "pin"] = Field(
        description="on: the agent chooses; off: keep the current profile; pin: switch to "
        "`profile` and keep it")
    profile: str | None = Field(default=None, pattern=NAME_PATTERN,
                                description="shipped profile to pin (pin only)")


@router.get("/api/profiles")
def list_profiles(_: ViewerDep, station: StationDep) -> list[ProfileSummary]:
    """Shipped profiles (by update rate) then custom ones."""
    out = []
    for name in station.profiles.shipped() + station.profiles.custom():
        shown = station.profiles.show(name)
        data = shown.get("profile", {})
        out.append(
            ProfileSummary(
                name=name,
                source=shown["source"],
                valid=shown["valid"],
                update_rate_hz=data.get("update_rate_hz"),
                model=data.get("model"),
            )
        )
    return out


@router.get("/api/profiles/{name}", responses=NOT_FOUND)
def show_profile(_: ViewerDep, station: StationDep, name: str = ProfileName) -> dict[str, Any]:
    """The profile, its derived quantities (both radars), problems and TI .cfg texts."""
    try:
        return station.profiles.show(name)
    except ProfileNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None


@router.post("/api/validate/profile")
def validate_profile(_: ViewerDep, data: ProfileData) -> Validation:
    """Check profile data against field and board limits; never stores or sends anything."""
    profile, problems = check_profile(data)
    if profile is None:
        return Validation(valid=False, problems=problems)
    return Validation(
        valid=not problems,
        problems=problems,
        derived=describe(profile, "draft", problems)["derived"],
    )


@router.put(
    "/api/profiles/{name}",
    responses={409: {"description": "shipped profile"}, 422: {"description": "invalid profile"}},
)
def save_profile(
    _: OperatorDep, station: StationDep, data: ProfileData, name: str = ProfileName
) -> dict[str, Any]:
    """Create or replace a custom profile (shipped profiles are read-only)."""
    try:
        return station.profiles.save(name, data)
    except ConfigError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, exc.problems) from None
    except ValueError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None


@router.delete("/api/profiles/{name}", status_code=204, responses={**NOT_FOUND, 409: {}})
def delete_profile(_: OperatorDep, station: StationDep, name: str = ProfileName) -> None:
    try:
        station.profiles.delete(name)
    except ProfileNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    except ValueError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None


@router.post(
    "/api/vehicles/{vehicle_id}/profile",
    responses={**COMMAND_RESPONSES, 422: {"description": "invalid profile"}},
)
async def switch_profile(
    _: OperatorDep, station: StationDep, req: SwitchRequest, vehicle_id: str = VehicleId
) -> Ack:
    """Switch the vehicle's profile: shipped ones by name, custom ones sent in full."""
    try:
        source = station.profiles.source(req.profile)
    except ProfileNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    if source == "shipped":
        return await relay(station, vehicle_id, ProfileSwitch(profile=req.profile))
    return await _send_edit(station, vehicle_id, station.profiles.data(req.profile))


@router.post(
    "/api/vehicles/{vehicle_id}/profile/edit",
    responses={**COMMAND_RESPONSES, 422: {"description": "invalid profile"}},
)
async def edit_profile(
    _: OperatorDep, station: StationDep, data: ProfileData, vehicle_id: str = VehicleId
) -> Ack:
    """Send an edited profile (chirp and preprocessing) to apply now; validated first."""
    return await _send_edit(station, vehicle_id, data)


async def _send_edit(station: StationDep, vehicle_id: str, data: dict[str, Any]) -> Ack:
    try:
        station.vehicles.get(vehicle_id)  # an unknown vehicle is 404 before any validation
    except VehicleUnavailableError as exc:
        raise HTTPException(exc.status, str(exc)) from None
    profile, problems = check_profile(data)
    if profile is None or problems:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, problems)
    return await relay(station, vehicle_id, ProfileEdit(profile=profile.to_toml_dict()))


@router.post(
    "/api/vehicles/{vehicle_id}/profile/auto",
    responses={**COMMAND_RESPONSES, 422: {"description": "pin without a profile, or a "
                                                        "profile with on / off"}},
)
async def profile_auto(
    _: OperatorDep, station: StationDep, req: AutoRequest, vehicle_id: str = VehicleId
) -> Ack:
    """Adaptive profile selection on the vehicle: on, off, or pin a shipped profile."""
    if (req.mode == "pin") != (req.profile is not None):
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            "profile: 'pin' names a profile, 'on' and 'off' do not")
    if req.profile is not None:
        try:
            source = station.profiles.source(req.profile)
        except ProfileNotFoundError as exc:
            raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
        if source != "shipped":
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                                f"profile {req.profile}: only shipped profiles can be pinned")
    return await relay(station, vehicle_id, ProfileAuto(mode=req.mode, profile=req.profile))
