"""Dependencies shared by the routes: the station, the caller's role, command relay.

``ViewerDep`` admits viewer and operator tokens, ``OperatorDep`` only the operator token.
A missing or unknown token is 401 (with ``WWW-Authenticate: Bearer``); a valid token with too
small a role (a viewer sending a command, an agent token on REST) is 403. Nothing reaches a
vehicle before these checks pass.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, HTTPException, Path, Request, WebSocket, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from groundstation.security import Role
from groundstation.station import Station
from groundstation.vehicles import CommandTimeoutError, VehicleUnavailableError
from onboard_agent.protocol import NAME_PATTERN, Ack, CommandBody

VehicleId = Path(pattern=NAME_PATTERN, description="the vehicle_id of the agent's hello")

_bearer = HTTPBearer(auto_error=False, description="operator or viewer token")

AUTH_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"description": "malformed request body"},
    413: {"description": "request body too large"},
    401: {"description": "missing or invalid token"},
    403: {"description": "token lacks the role this route needs"},
}
COMMAND_RESPONSES: dict[int | str, dict[str, Any]] = {
    404: {"description": "unknown vehicle"},
    409: {"description": "vehicle not connected"},
    503: {"description": "command link congested"},
    504: {"description": "no acknowledgement in time"},
}


def get_station(request: Request) -> Station:
    station: Station = request.app.state.station
    return station


StationDep = Annotated[Station, Depends(get_station)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _role(station: Station, creds: HTTPAuthorizationCredentials | None, need: Role) -> Role:
    if creds is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "missing bearer token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    role = station.tokens.role_of(creds.credentials)
    if role is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "invalid token", headers={"WWW-Authenticate": "Bearer"}
        )
    if role < need:
        raise HTTPException(status.HTTP_403_FORBIDDEN, f"this needs the {need.name.lower()} token")
    return role


def require_viewer(station: StationDep, creds: Credentials) -> Role:
    return _role(station, creds, Role.VIEWER)


def require_operator(station: StationDep, creds: Credentials) -> Role:
    return _role(station, creds, Role.OPERATOR)


ViewerDep = Annotated[Role, Depends(require_viewer)]
OperatorDep = Annotated[Role, Depends(require_operator)]


def browser_role(station: Station, ws: WebSocket) -> Role | None:
    """Role from the ``bearer, <token>`` subprotocol pair a browser offers (None = refuse)."""
    offered = ws.scope.get("subprotocols") or []
    if len(offered) != 2 or offered[0] != "bearer":
        return None
    return station.tokens.role_of(offered[1])


async def relay(station: Station, vehicle_id: str, body: CommandBody) -> Ack:
    """Send a command and return its ack; HTTP errors when it cannot be delivered."""
    try:
        return await station.command(vehicle_id, body)
    except VehicleUnavailableError as exc:
        raise HTTPException(exc.status, str(exc)) from None
    except CommandTimeoutError as exc:
        raise HTTPException(status.HTTP_504_GATEWAY_TIMEOUT, str(exc)) from None
