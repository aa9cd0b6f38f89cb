"""``batmobility px4 params [--apply CONNECTION]`` (the PX4 parameters radar flow needs) and
``batmobility px4 sim`` (run the simulated PX4 on loopback UDP for an agent to connect to)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from onboard_agent.errors import UserError
from onboard_agent.flight.link import LinkConfig, MavLink
from onboard_agent.flight.params import LATENCY_MS, ParamClient, recommended_for_profile
from onboard_agent.radar.profile import load_profile
from onboard_agent.tomlio import load_model

px4_app = typer.Typer(help="PX4 setup for radar flow + range (no GPS).", no_args_is_help=True)


@px4_app.command("params")
def params(
    apply: Annotated[str, typer.Option(help="pymavlink connection to write them to, e.g. "
                                            "udpin:0.0.0.0:14540 or /dev/ttyTHS1")] = "",
    profile: Annotated[str, typer.Option(help="profile flown (its frame sets the range "
                                              "delay)")] = "40hz",
    latency_ms: Annotated[float, typer.Option(help="a frame's last chirp -> its flow at PX4 "
                                                   "(agent processing + link), ms; the demo "
                                                   "prints the processing as 'latency'")
                          ] = LATENCY_MS,
    mag_decl_deg: Annotated[float | None, typer.Option(
        help="the site's magnetic declination, deg east (EKF2_MAG_DECL): without GPS EKF2 "
             "cannot look it up and its heading is off by it; PX4 SITL's default home: 3.4"
    )] = None,
    baud: Annotated[int, typer.Option(help="serial baud rate")] = 921600,
) -> None:
    """Print the parameters (name, value, why); with --apply, write and verify each, then save
    them to PX4's storage (MAV_CMD_PREFLIGHT_STORAGE) so a reboot keeps them."""
    p = load_profile(profile)
    plist = recommended_for_profile(p, latency_ms, mag_decl_deg)
    if mag_decl_deg is None:
        typer.echo("EKF2_MAG_DECL is left as it is: without GPS give the site's declination "
                   "with --mag-decl-deg D, or EKF2's heading is off by it")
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
        client.save()
        typer.echo("saved to PX4's parameter storage")
        if any(prm.reboot for prm in plist):
            typer.echo("some parameters take effect after a PX4 reboot")
    finally:
        link.close()


@px4_app.command("signing-key")
def signing_key(
    key_file: Annotated[Path, typer.Argument(help="where to write the new key (mode 0600)")],
    setup: Annotated[str, typer.Option(help="also send it to PX4 over this connection "
                                            "(USB, vehicle disarmed), e.g. /dev/ttyACM0")] = "",
    baud: Annotated[int, typer.Option(help="serial baud rate")] = 921600,
) -> None:
    """Make a MAVLink 2 signing key for [mavlink].signing_key_file; with --setup, provision
    PX4 with it (SETUP_SIGNING). See docs/flight.md, "MAVLink signing"."""
    import os
    import secrets

    if key_file.exists():
        raise UserError(f"{key_file} exists; PX4 and the agent share one key, remove it first")
    key = secrets.token_bytes(32)
    fd = os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")
    typer.echo(f"wrote {key_file} (0600)")
    if not setup:
        return
    link = MavLink(LinkConfig(connection=setup, baud=baud)).start()
    try:
        if not link.wait_up(10.0):
            raise UserError(f"--setup {setup!r}: no PX4 heartbeat within 10 s")
        link.provision_signing(key)
        typer.echo(f"sent SETUP_SIGNING to system {link.target_system}; PX4 signs from now on")
    finally:
        link.close()


@px4_app.command("sim")
def sim(
    port: Annotated[int, typer.Option(help="UDP port the simulated PX4 listens on")] = 14580,
    peer_port: Annotated[int, typer.Option(help="port it sends to until a peer writes")] = 14540,
    duration_s: Annotated[float, typer.Option(help="stop after this many s (0 = Ctrl-C)")] = 0.0,
) -> None:
    """Run the simulated PX4 on 127.0.0.1 (like SITL's onboard link); print its state 1 Hz."""
    import time

    from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig

    cfg = load_model(SimVehicleConfig, {"listen_port": port, "peer_port": peer_port}, "px4 sim")
    try:
        vehicle = SimVehicle(cfg).start()
    except OSError as exc:
        raise UserError(f"px4 sim --port {port}: cannot bind 127.0.0.1:{port} ({exc})") from None
    typer.echo(f"simulated PX4 on udp 127.0.0.1:{vehicle.port}, sending to 127.0.0.1:{peer_port}"
               f" until a peer writes; agent connection: udpin:127.0.0.1:{peer_port}")
    end = time.monotonic() + duration_s if duration_s > 0 else float("inf")
    t0 = vehicle.clock.now()
    try:
        while time.monotonic() < end:
            time.sleep(min(1.0, max(0.0, end - time.monotonic())))
            t = vehicle.truth()
            armed = "ARMED" if t.armed else "disarmed"
            est = "valid" if vehicle.est.valid else "invalid"
            typer.echo(f"t {t.t - t0:7.1f} s  {vehicle.mode.name:10s} {armed:8s} "
                       f"N {t.position[0]:6.2f} E {t.position[1]:6.2f} alt "
                       f"{abs(t.altitude_m):5.2f} m  yaw {t.yaw * 57.29578:6.1f} deg  "
                       f"velocity estimate {est}")
    except KeyboardInterrupt:
        pass
    finally:
        vehicle.close()


def register(app: typer.Typer) -> None:
    app.add_typer(px4_app, name="px4")
