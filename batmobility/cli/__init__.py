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


# Subcommand modules, in the order their commands appear in --help. Each has
# ``register(app)``; ``train`` creates the ``evaluate`` group that ``agent`` and ``demo``
# extend.
COMMAND_MODULES: tuple[str, ...] = (
    "profiles", "groundstation", "vehicles", "mission", "px4", "record", "calibrate", "sim",
    "train", "agent", "demo", "evaluate_ego", "evaluate_level", "evaluate_heldout", "bench",
    "bench_radar", "bench_models", "bench_scale",
)


def _register() -> None:
    import importlib

    for name in COMMAND_MODULES:
        importlib.import_module(f"batmobility.cli.{name}").register(app)


_register()


def main() -> None:
    """Console entry point: run the CLI, turning user errors into one-line messages."""
    try:
        app()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
