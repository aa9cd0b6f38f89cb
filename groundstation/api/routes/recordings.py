"""Recordings: station-side rerun sessions (start, stop, list, download, a short-lived link
for the rerun viewer: :mod:`groundstation.shares`) and the vehicle's onboard recording
switch."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Path, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from groundstation.api.deps import (
    AUTH_RESPONSES,
    COMMAND_RESPONSES,
    OperatorDep,
    StationDep,
    ViewerDep,
    relay,
)
from onboard_agent.names import NAME_PATTERN as NAMES
from onboard_agent.protocol import NAME_PATTERN, Ack, RecordingSwitch

router = APIRouter(tags=["recordings"], responses=AUTH_RESPONSES)
REC_PATTERN = NAMES


class Recording(BaseModel):
    name: str
    size_bytes: int
    modified: float
    active: bool


class Recordings(BaseModel):
    active: str | None
    dropped: int = Field(description="items the recorder could not keep up with")
    recordings: list[Recording]


class StartRequest(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
    name: str | None = Field(default=None, pattern=REC_PATTERN)


class RecordingName(BaseModel):
    name: str | None


class ShareLink(BaseModel):
    url: str = Field(description="path on this station; `rerun http://<station><url>` opens it")
    expires_s: float


class OnboardRequest(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
    on: bool


@router.get("/api/recordings")
def list_recordings(_: ViewerDep, station: StationDep) -> Recordings:
    rec = station.recorder
    items = [Recording(**vars(r)) for r in rec.list()]
    return Recordings(active=rec.active, dropped=rec.dropped, recordings=items)


@router.post("/api/recordings/start", responses={409: {"description": "busy or exists"}})
def start_recording(_: OperatorDep, station: StationDep, req: StartRequest) -> RecordingName:
    """Start recording every vehicle to ``<name>.rrd`` (default name: the start time)."""
    try:
        return RecordingName(name=station.recorder.start(req.name))
    except ValueError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None


@router.post("/api/recordings/stop")
def stop_recording(_: OperatorDep, station: StationDep) -> RecordingName:
    """Stop and flush the active recording (name null when none was running)."""
    return RecordingName(name=station.recorder.stop())


@router.get(
    "/api/recordings/{name}/file",
    response_class=FileResponse,
    responses={
        404: {"description": "no such recording"},
        200: {"content": {"application/octet-stream": {}}},
    },
)
def download_recording(
    _: ViewerDep, station: StationDep, name: str = Path(pattern=REC_PATTERN)
) -> FileResponse:
    """The ``.rrd`` file (open it with the rerun viewer)."""
    path = station.recorder.path(name)
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"recording {name!r} not found")
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


@router.post("/api/recordings/{name}/share", responses={404: {"description": "no such recording"}})
def share_recording(
    _: ViewerDep, station: StationDep, name: str = Path(pattern=REC_PATTERN)
) -> ShareLink:
    """A link to the ``.rrd`` that works without a token for ``expires_s`` (for the rerun
    viewer, which cannot send a header)."""
    if not station.recorder.path(name).is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"recording {name!r} not found")
    key = station.shares.create(name)
    return ShareLink(url=f"/api/recordings/shared/{key}/{name}.rrd",
                     expires_s=station.shares.ttl_s)


shared = APIRouter(tags=["recordings"])


@shared.get(
    "/api/recordings/shared/{key}/{file}",
    response_class=FileResponse,
    responses={
        404: {"description": "unknown or expired link"},
        200: {"content": {"application/octet-stream": {}}},
    },
)
def shared_recording(
    station: StationDep,
    key: str = Path(pattern=r"^[A-Za-z0-9_-]{32}$"),
    file: str = Path(pattern=r"^[a-z0-9][a-z0-9._-]{0,63}\.rrd$"),
) -> FileResponse:
    """The recording a share link names (no token: the key is the permission)."""
    name = file.removesuffix(".rrd")
    path = station.recorder.path(name)
    if not station.shares.allows(key, name) or not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, "unknown or expired link")
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


@router.post("/api/vehicles/{vehicle_id}/recording", responses=COMMAND_RESPONSES)
async def onboard_recording(
    _: OperatorDep,
    station: StationDep,
    req: OnboardRequest,
    vehicle_id: str = Path(pattern=NAME_PATTERN),
) -> Ack:
    """Switch the vehicle's onboard recording (raw captures, telemetry log) on or off."""
    return await relay(station, vehicle_id, RecordingSwitch(on=req.on))
