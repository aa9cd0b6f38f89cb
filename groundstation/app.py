"""Assembles the ground-station app: middleware, routers, the dashboard, the lifespan.

``create_app(settings)`` loads (or generates and prints once) the tokens, then builds the
FastAPI app (Swagger UI at ``/docs`` only with ``docs = true``: it loads from a CDN; the
schema at ``/openapi.json`` is always there). Every HTTP response carries the security
headers of :mod:`groundstation.headers`. The lifespan starts the viser 3D view and the
recorder and stops them again. CORS is closed by default (the dashboard is same-origin);
``cors_origins`` opens it to named origins only, for GET/POST/PUT/DELETE with the
Authorization and Content-Type headers.
"""

from __future__ import annotations

import contextlib
import re
import sys
from collections.abc import AsyncIterator

from fastapi import FastAPI, Request, Response
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse

from groundstation.api.routes import agent, auth, missions, profiles, recordings, vehicles, viz
from groundstation.headers import SecurityHeaders, dashboard_csp
from groundstation.limits import BodyLimit
from groundstation.scene import SceneView
from groundstation.security import load_tokens
from groundstation.settings import Settings
from groundstation.station import Station
from onboard_agent import __version__


def create_app(settings: Settings) -> FastAPI:
    tokens, generated = load_tokens(settings)
    if generated:
        _announce(settings, tokens.operator, tokens.viewer, generated)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # viser has no authentication: loopback only, browsers go through /viz/ (routes/viz.py)
        scene = SceneView("127.0.0.1", settings.viser_port) if settings.viser else None
        station = Station(settings, tokens, scene)
        app.state.station = station
        try:
            yield
        finally:
            station.close()

    app = FastAPI(
        docs_url="/docs" if settings.docs else None,
        redoc_url=None,
        title="BatMobility ground station",
        version=__version__,
        description="Vehicles, profiles, missions and recordings of the BatMobility agents. "
        "Send `Authorization: Bearer <token>` (viewer token to read, operator token to command).",
        lifespan=lifespan,
    )
    app.add_middleware(BodyLimit, max_bytes=settings.max_request_bytes)
    app.add_middleware(SecurityHeaders, csp=dashboard_csp(settings.web_dir / "index.html"))
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "PUT", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
            allow_credentials=False,
        )
    for module in (auth, vehicles, agent, profiles, missions, recordings, viz):
        app.include_router(module.router)
    app.include_router(recordings.shared)
    app.frontend("/", directory=settings.web_dir)
    app.add_exception_handler(405, _method_not_allowed)
    return app


async def _method_not_allowed(request: Request, exc: Exception) -> Response:
    """405 with ``Allow`` listing every method of the path (not just the first route's)."""
    path = request.url.path
    allowed = sorted(
        method.upper()
        for template, ops in request.app.openapi()["paths"].items()
        if re.fullmatch(re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template)), path)
        for method in ops
    )
    headers = {"Allow": ", ".join(allowed)} if allowed else None
    return JSONResponse({"detail": "Method Not Allowed"}, 405, headers=headers)


def _announce(settings: Settings, operator: str, viewer: str, new: list[str]) -> None:
    """Print newly generated tokens once (they are kept in <data_dir>/tokens.toml)."""
    shown = {"operator": operator, "viewer": viewer}
    lines = [f"Generated ground-station tokens (kept in {settings.data_dir / 'tokens.toml'}):"]
    lines += [f"  {name:8s} {shown[name]}" for name in new]
    if "operator" in new:
        scheme = "https" if settings.tls else "http"
        lines.append(f"Dashboard: {scheme}://{settings.host}:{settings.port}/#token={operator}")
    lines.append("Vehicles connect with their own keys: batmobility vehicles enrol <vehicle_id>")
    print("\n".join(lines), file=sys.stderr, flush=True)
