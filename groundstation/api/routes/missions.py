"""Missions: validate, upload, start, pause, abort, status."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, status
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
from groundstation.missions import MissionCheck, check_mission
from groundstation.profiles import ProfileNotFoundError, check_profile
from groundstation.station import Station
from groundstation.vehicles import VehicleUnavailableError
from onboard_agent.names import NAME_PATTERN as MISSION_NAME
from onboard_agent.protocol import (
    NAME_PATTERN,
    Ack,
    MissionAbort,
    MissionPause,
    MissionStart,
    MissionUpload,
)
from onboard_agent.radar.profile import Profile

router = APIRouter(tags=["missions"], responses=AUTH_RESPONSES)


class ValidateRequest(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
    mission: dict[str, Any] = Field(description="the mission document (flight schema, as JSON)")
    profile: str = Field(default="40hz", pattern=NAME_PATTERN, description="for the v_max limit")


class UploadRequest(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
    mission: dict[str, Any] = Field(description="the mission document (flight schema, as JSON)")
    mission_id: str = Field(default="mission", pattern=MISSION_NAME)


class MissionStatus(BaseModel):
    vehicle_id: str
    mission_id: str | None
    mission: dict[str, Any] | None
    progress: dict[str, Any] | None


def _profile(station: Station, name: str) -> Profile:
    try:
        data = station.profiles.data(name)
    except ProfileNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    profile, problems = check_profile(data)
    if profile is None or problems:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, problems)
    return profile


@router.post("/api/validate/mission", responses={404: {"description": "unknown profile"}})
def validate(_: ViewerDep, station: StationDep, req: ValidateRequest) -> MissionCheck:
    """Check a mission against the flight schema (speed limit from ``profile``'s v_max)
    without sending it anywhere."""
    return check_mission(req.mission, _profile(station, req.profile))[0]


@router.post(
    "/api/vehicles/{vehicle_id}/mission",
    responses={**COMMAND_RESPONSES, 422: {"description": "invalid mission"}},
)
async def upload(
    _: OperatorDep, station: StationDep, req: UploadRequest, vehicle_id: str = VehicleId
) -> Ack:
    """Validate with the vehicle's current profile (in auto mode its fastest shipped one: it
    switches before a faster step), then upload the validated document (not the one sent);
    the vehicle re-validates and its ack has the final word."""
    try:
        session = station.vehicles.get(vehicle_id)
    except VehicleUnavailableError as exc:
        raise HTTPException(exc.status, str(exc)) from None
    name = station.vehicle_profile(session)
    if getattr(session.latest.get("state"), "profile_mode", "manual") == "auto":
        shipped = [p for p in session.hello.profiles if p in station.profiles.shipped()]
        name = max(shipped, key=lambda p: _profile(station, p).down.v_max_m_s, default=name)
    check, doc = check_mission(req.mission, _profile(station, name))
    if doc is None:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, check.problems)
    ack = await relay(station, vehicle_id, MissionUpload(mission_id=req.mission_id, mission=doc))
    if ack.ok:
        session.mission, session.mission_id = doc, req.mission_id
    return ack


@router.post("/api/vehicles/{vehicle_id}/mission/start", responses=COMMAND_RESPONSES)
async def start(_: OperatorDep, station: StationDep, vehicle_id: str = VehicleId) -> Ack:
    return await relay(station, vehicle_id, MissionStart())


@router.post("/api/vehicles/{vehicle_id}/mission/pause", responses=COMMAND_RESPONSES)
async def pause(_: OperatorDep, station: StationDep, vehicle_id: str = VehicleId) -> Ack:
    return await relay(station, vehicle_id, MissionPause())


@router.post("/api/vehicles/{vehicle_id}/mission/abort", responses=COMMAND_RESPONSES)
async def abort(_: OperatorDep, station: StationDep, vehicle_id: str = VehicleId) -> Ack:
    """Abort the mission now; the vehicle holds position."""
    return await relay(station, vehicle_id, MissionAbort())


@router.get("/api/vehicles/{vehicle_id}/mission", responses={404: {"description": "unknown"}})
def mission_status(_: ViewerDep, station: StationDep, vehicle_id: str = VehicleId) -> MissionStatus:
    """The last uploaded mission and the vehicle's latest progress report."""
    try:
        session = station.vehicles.get(vehicle_id)
    except VehicleUnavailableError as exc:
        raise HTTPException(exc.status, str(exc)) from None
    progress = session.latest.get("mission")
    shown = progress.model_dump(mode="json") if progress else None
    return MissionStatus(
        vehicle_id=vehicle_id,
        mission_id=session.mission_id,
        mission=session.mission,
        progress=shown,
    )
