"""``batmobility mission validate FILE`` and ``batmobility mission run FILE --sim``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from onboard_agent.errors import UserError
from onboard_agent.flight.clock import ScaledClock, WallClock
from onboard_agent.flight.executor import MissionEvent
from onboard_agent.flight.mission import load_mission, step_seconds
from onboard_agent.radar.profile import load_profile

mission_app = typer.Typer(help="Velocity missions: validate a mission file or fly it.",
                          no_args_is_help=True)

ProfileOpt = Annotated[str, typer.Option(help="profile whose v_max caps the speed")]


def _parse_room(room: str) -> tuple[float, float]:
    try:
        length, width = (float(x) for x in room.lower().split("x"))
    except ValueError:
        raise UserError(f"--room {room!r}: expected LENGTHxWIDTH in metres, e.g. 6x4") from None
    if not (1.0 <= length <= 100 and 1.0 <= width <= 100):
        raise UserError(f"--room {room!r}: each side must be within [1, 100] m")
    return length, width


@mission_app.command("validate")
def validate(file: Path, profile: ProfileOpt = "40hz") -> None:
    """Check a mission file against its limits and the profile's v_max; list the steps."""
    v_max = load_profile(profile).down.v_max_m_s
    m = load_mission(file, v_max)
    typer.echo(f"{file}: valid mission {m.name!r}, {len(m.steps)} steps, speed limit "
               f"{m.speed_limit(v_max):.2f} m/s (profile {profile} v_max {v_max:.2f})")
    for i, s in enumerate(m.steps):
        fields = ", ".join(f"{k}={v:g}" for k, v in s.model_dump().items() if k != "type")
        typer.echo(f"  {i:2d} {s.type:22s} {fields}  (~{step_seconds(s):.0f} s)")


@mission_app.command("run")
def run(
    file: Path,
    sim: Annotated[bool, typer.Option("--sim", help="fly against the simulated PX4")] = False,
    profile: ProfileOpt = "40hz",
    time_scale: Annotated[float, typer.Option(help="sim clock speed-up (1 = real time)")] = 1.0,
    room: Annotated[str, typer.Option(help="sim walls: LENGTHxWIDTH m room around the "
                                            "start, '' for open space")] = "",
) -> None:
    """Fly a mission end to end (``--sim``: simulated PX4 over UDP on 127.0.0.1)."""
    if not sim:
        raise UserError("mission run: flying real PX4 needs the radar pipeline "
                        "(`batmobility agent`); use --sim for the simulated PX4")
    from onboard_agent.sim.px4.ideal import LABEL
    from onboard_agent.sim.px4.ideal import room as make_room
    from onboard_agent.sim.px4.run import run_sim_mission

    p = load_profile(profile)
    m = load_mission(file, p.down.v_max_m_s)
    walls = make_room(*_parse_room(room)) if room else []
    if not 1.0 <= time_scale <= 20.0:
        raise UserError(f"--time-scale {time_scale:g}: must be within [1, 20]")
    clock = ScaledClock(time_scale) if time_scale != 1.0 else WallClock()
    typer.echo(f"mission {m.name!r}: {len(m.steps)} steps, simulated PX4 on 127.0.0.1, "
               f"flow at {p.update_rate_hz:g} Hz from {LABEL}; obstacles {LABEL}"
               f"{f' in a {room} m room' if room else ' (open space)'}")

    t0: list[float] = []

    def show(e: MissionEvent) -> None:
        if not t0:
            t0.append(e.t)
        step = f"step {e.step}" if e.step >= 0 else "      "
        typer.echo(f"[{e.t - t0[0]:7.2f} s] {step:8s} {e.kind:9s} {e.message}")

    r = run_sim_mission(m, p.update_rate_hz, clock, walls, show)
    last = r.track[-1] if r.track else None
    where = (f"; truth at N {last.position[0]:.2f} m, E {last.position[1]:.2f} m, yaw "
             f"{last.yaw * 57.29578:.0f} deg" if last else "")
    typer.echo(f"result: {r.state}; max altitude {r.max_altitude_m:.2f} m; flow messages "
               f"{r.flow_sent}, setpoints {r.setpoints_sent}{where}")
    if r.state != "finished":
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.add_typer(mission_app, name="mission")
