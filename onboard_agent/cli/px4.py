"""``batmobility px4 params [--apply CONNECTION]``: the PX4 parameters radar flow needs."""

from __future__ import annotations

from typing import Annotated

import typer

from onboard_agent.errors import UserError
from onboard_agent.flight.flow import FlowLimits
from onboard_agent.flight.link import LinkConfig, MavLink
from onboard_agent.flight.params import ParamClient, recommended_params
from onboard_agent.radar.profile import load_profile

px4_app = typer.Typer(help="PX4 setup for radar flow + range (no GPS).", no_args_is_help=True)


@px4_app.command("params")
def params(
    apply: Annotated[str, typer.Option(help="pymavlink connection to write them to, e.g. "
                                            "udpin:0.0.0.0:14540 or /dev/ttyTHS1")] = "",
    profile: Annotated[str, typer.Option(help="profile (sets the latency default)")] = "40hz",
    latency_ms: Annotated[float, typer.Option(help="radar + link latency; default one "
                                                   "frame period")] = -1.0,
    baud: Annotated[int, typer.Option(help="serial baud rate")] = 921600,
) -> None:
    """Print the parameters (name, value, why); with --apply, write and verify each."""
    p = load_profile(profile)
    lim = FlowLimits()
    latency = latency_ms if latency_ms >= 0 else 1000.0 / p.update_rate_hz
    plist = recommended_params(lim.min_distance_m, lim.max_distance_m, lim.max_flow_rad_s,
                               latency)
    if not apply:
        for prm in plist:
            reboot = "  (reboot)" if prm.reboot else ""
            typer.echo(f"{prm.name:18s} {prm.shown:>8s}  {prm.why}{reboot}")
        return
    link = MavLink(LinkConfig(connection=apply, baud=baud)).start()
    try:
        if not link.wait_up(10.0):
            raise UserError(f"--apply {apply!r}: no PX4 heartbeat within 10 s")
        client = ParamClient(link)
        for prm in plist:
            got = client.set(prm)
            typer.echo(f"set {prm.name:18s} = {got:g}")
        if any(prm.reboot for prm in plist):
            typer.echo("some parameters take effect after a PX4 reboot")
    finally:
        link.close()


def register(app: typer.Typer) -> None:
    app.add_typer(px4_app, name="px4")
