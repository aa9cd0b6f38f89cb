"""Who am I: lets the dashboard check a token before opening its stream.

``GET /api/auth`` answers 401 to a token it does not know, like every other route.
``GET /api/auth/check`` is the one public route: it answers 200 with ``role`` null for a
missing or unknown token, so an open dashboard finds out that its token went stale (the
station restarted with new tokens) without a failed request, then stops polling and asks
for a token. It tells no more than ``/api/auth`` does (whether a token is valid)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header
from pydantic import BaseModel

from groundstation.api.deps import AUTH_RESPONSES, StationDep, ViewerDep

router = APIRouter(prefix="/api/auth", tags=["auth"])


class WhoAmI(BaseModel):
    role: str


class TokenCheck(BaseModel):
    role: str | None


@router.get("", responses=AUTH_RESPONSES)
def whoami(role: ViewerDep) -> WhoAmI:
    """The role of the presented token (viewer or operator)."""
    return WhoAmI(role=role.name.lower())


@router.get("/check")
def check(
    station: StationDep,
    authorization: Annotated[str | None, Header(description="Bearer <token>")] = None,
) -> TokenCheck:
    """The role of the presented token, null for a missing or unknown one (always 200; no
    security scheme: it is the one route that answers without a token)."""
    scheme, _, given = (authorization or "").partition(" ")
    role = station.tokens.role_of(given.strip()) if scheme.lower() == "bearer" else None
    return TokenCheck(role=role.name.lower() if role is not None else None)
