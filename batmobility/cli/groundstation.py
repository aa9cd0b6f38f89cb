"""``batmobility groundstation``: the FastAPI ground station, its dashboard and 3D view."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from batmobility.cli.bench import bench_group


def groundstation(
    host: Annotated[
        str | None,
        typer.Option(
            help="bind address [default: 127.0.0.1; keep it unless the LAN needs the station]"
        ),
    ] = None,
    port: Annotated[int | None, typer.Option(help="HTTP port [default: 8000]")] = None,
    config: Annotated[
        Path | None, typer.Option(help="settings TOML (see docs/groundstation.md)")
    ] = None,
    data_dir: Annotated[
        Path | None, typer.Option(help="tokens, recordings, custom profiles")
    ] = None,
    viser_port: Annotated[int | None, typer.Option(help="port of the viser 3D view")] = None,
    no_viser: Annotated[bool, typer.Option("--no-viser", help="run without the 3D view")] = False,
    certfile: Annotated[
        Path | None, typer.Option(help="TLS certificate (PEM); serve https:// and wss://")
    ] = None,
    keyfile: Annotated[Path | None, typer.Option(help="TLS private key (PEM)")] = None,
) -> None:
    """Run the ground station: REST + WebSocket API, the browser dashboard, the viser 3D
    view and rerun recordings. Agents connect to ws://HOST:PORT/api/agent.

    Tokens not set in the settings file or environment (BATMOBILITY_GS_OPERATOR_TOKEN,
    ..._VIEWER_TOKEN) are generated at first start and printed once. Vehicles need their own
    keys: `batmobility vehicles enrol <vehicle_id>`. Binding beyond loopback without
    --certfile/--keyfile prints a warning.
    """
    import uvicorn

    from groundstation.app import create_app
    from groundstation.settings import load_settings

    settings = load_settings(
        config,
        host=host,
        port=port,
        data_dir=data_dir,
        viser_port=viser_port,
        viser=False if no_viser else None,
        certfile=certfile,
        keyfile=keyfile,
    )
    warning = settings.exposure_warning()
    if warning:
        typer.echo(warning, err=True)
    app = create_app(settings)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level="info",
        ws_max_size=1 << 20,
        ssl_certfile=settings.certfile,
        ssl_keyfile=settings.keyfile,
    )


def bench_groundstation(
    browsers: Annotated[int, typer.Option(min=1, max=200, help="browser clients")] = 20,
    seconds: Annotated[float, typer.Option(min=1, max=600, help="per phase")] = 10.0,
    rate: Annotated[float, typer.Option(min=1, max=200, help="agent update rate, Hz")] = 50.0,
) -> None:
    """Agent send() cost and end-to-end latency with 0, 1 and N browsers (real sockets)."""
    from batmobility.bench.station import report, run_bench

    typer.echo(f"ground station fan-out: {rate:g} Hz telemetry, {seconds:g} s per phase")
    typer.echo(report(run_bench(browsers, seconds, rate)))


def register(app: typer.Typer) -> None:
    app.command("groundstation")(groundstation)
    bench_group(app).command("groundstation")(bench_groundstation)
