"""Who am I: lets the dashboard check a token before opening its stream."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from groundstation.api.deps import AUTH_RESPONSES, ViewerDep

router = APIRouter(prefix="/api/auth", tags=["auth"], responses=AUTH_RESPONSES)


class WhoAmI(BaseModel):
    role: str


@router.get("")
def whoami(role: ViewerDep) -> WhoAmI:
    """The role of the presented token (viewer or operator)."""
    return WhoAmI(role=role.name.lower())
