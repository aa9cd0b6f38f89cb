"""Who am I: lets the dashboard check a token before opening its stream.

``GET /api/auth`` answers 401 to a token it does not know, like every other route.
``GET /api/auth/check`` is the one public route: it answers 200 with ``role`` null for a
missing or unknown token, so an open dashboard finds out that its token went stale (the
station restarted with new tokens) without a failed request, then stops polling and asks
for a token. It tells no more than ``/api/auth`` does (whether a token is valid)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from groundstation.api.deps import AUTH_RESPONSES, Credentials, StationDep, ViewerDep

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
def check(station: StationDep, creds: Credentials) -> TokenCheck:
    """The role of the presented token, null for a missing or unknown one (always 200)."""
    role = station.tokens.role_of(creds.credentials if creds is not None else None)
    return TokenCheck(role=role.name.lower() if role is not None else None)
