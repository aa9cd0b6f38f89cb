"""Where the viser 3D view listens, so the dashboard can link or embed it."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from groundstation.api.deps import AUTH_RESPONSES, StationDep, ViewerDep

router = APIRouter(prefix="/api/viz", tags=["viz"], responses=AUTH_RESPONSES)


class Viz(BaseModel):
    viser_port: int | None


@router.get("")
def viz(_: ViewerDep, station: StationDep) -> Viz:
    """The viser port (null when the 3D view is disabled); same host as this page."""
    return Viz(viser_port=station.scene.port if station.scene is not None else None)
