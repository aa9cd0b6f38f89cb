"""The ``batmobility`` command: one entry point, one module per subcommand group.

Each module in this package defines a ``typer.Typer`` (or a single command function) and is
registered below. User errors (:class:`onboard_agent.errors.UserError`) are printed as one
clear message with exit code 2, never as a traceback.
"""

from __future__ import annotations

import sys

import typer

from onboard_agent.errors import UserError

app = typer.Typer(
    name="batmobility",
    help=(
        "Radar-only drone perception (BatMobility, MobiCom 2023).\n\n"
        "Downward radar -> doppler-angle heatmaps -> CNN -> optical flow for PX4; forward "
        "radar -> Capon heatmaps -> obstacle probabilities -> collision avoidance.\n\n"
        "Start with `batmobility profiles` to see the radar profiles and "
        "`batmobility cfg 40hz --radar down` for the TI mmWave .cfg of one."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    from onboard_agent.cli import profiles as _profiles

    _profiles.register(app)
    from onboard_agent.cli import agent as _agent

    _agent.register(app)
    from onboard_agent.cli import demo as _demo

    _demo.register(app)
    from onboard_agent.cli import record as _record

    _record.register(app)
    from onboard_agent.cli import bench_radar as _bench_radar

    _bench_radar.register(app)
    from onboard_agent.cli import train as _train

    _train.register(app)
    from onboard_agent.cli import bench_models as _bench_models

    _bench_models.register(app)
    from onboard_agent.cli import bench as _bench

    _bench.register(app)
    from onboard_agent.cli import groundstation as _groundstation

    _groundstation.register(app)
    from onboard_agent.cli import mission as _mission

    _mission.register(app)
    from onboard_agent.cli import px4 as _px4

    _px4.register(app)
    from onboard_agent.cli import sim as _sim

    _sim.register(app)


_register()


def main() -> None:
    """Console entry point: run the CLI, turning user errors into one-line messages."""
    try:
        app()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
