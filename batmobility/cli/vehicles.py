"""``batmobility vehicles enrol|revoke|list``: the ground station's per-vehicle agent keys."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from groundstation.enrolment import VehicleKeys

vehicles_app = typer.Typer(
    help="Enrol vehicles at the ground station (one key per vehicle id), revoke, list.",
    no_args_is_help=True,
)

ConfigOpt = Annotated[Path | None, typer.Option(help="the station's settings TOML")]
DataDirOpt = Annotated[Path | None, typer.Option(help="the station's data directory")]


def _keys(config: Path | None, data_dir: Path | None) -> VehicleKeys:
    from groundstation.enrolment import VehicleKeys
    from groundstation.settings import load_settings

    return VehicleKeys.in_dir(load_settings(config, data_dir=data_dir).data_dir)


@vehicles_app.command("enrol")
def enrol(
    vehicle_id: Annotated[str, typer.Argument(help="the vehicle_id its agent says hello as")],
    config: ConfigOpt = None,
    data_dir: DataDirOpt = None,
) -> None:
    """Make a new key for VEHICLE_ID (replacing any old one) and print it once; put it in
    the agent's BATMOBILITY_AGENT_TOKEN (or [groundstation].token)."""
    keys = _keys(config, data_dir)
    key = keys.enrol(vehicle_id)
    typer.echo(f"vehicle {vehicle_id} enrolled in {keys.path} (shown once, not stored):")
    typer.echo(key)


@vehicles_app.command("revoke")
def revoke(
    vehicle_id: Annotated[str, typer.Argument(help="the vehicle to refuse from now on")],
    config: ConfigOpt = None,
    data_dir: DataDirOpt = None,
) -> None:
    """Remove VEHICLE_ID's key: its next hello is refused, a live connection is closed."""
    from onboard_agent.errors import UserError

    if not _keys(config, data_dir).revoke(vehicle_id):
        raise UserError(f"vehicle {vehicle_id!r} is not enrolled")
    typer.echo(f"vehicle {vehicle_id} revoked")


@vehicles_app.command("list")
def list_vehicles(config: ConfigOpt = None, data_dir: DataDirOpt = None) -> None:
    """Enrolled vehicle ids and when each was enrolled (UTC)."""
    for vid, t in _keys(config, data_dir).enrolled().items():
        when = dt.datetime.fromtimestamp(t, dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
        typer.echo(f"{vid}\t{when}")


def register(app: typer.Typer) -> None:
    app.add_typer(vehicles_app, name="vehicles")
