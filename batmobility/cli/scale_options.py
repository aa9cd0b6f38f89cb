"""The options every command that runs independent jobs shares (``dataset make``, ``evaluate
visibility``, ``sweep``, ``train``, ``evaluate flight``): where the jobs run
(:func:`batmobility.scale.open_runner`, docs/scaling.md)."""

from __future__ import annotations

from typing import Annotated

import typer

from onboard_agent.jobs import DEFAULT_MAX_RETRIES

RayAddressOpt = Annotated[
    str | None,
    typer.Option("--ray-address", help="Ray cluster to run the jobs on (host:port of the head; "
                 "default $RAY_ADDRESS, else a local Ray instance, or a local process pool "
                 "without Ray)"),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option(min=1, max=4096, help="jobs at once (local default 2; on a cluster default: "
                 "as many as its CPUs allow)"),
]
MaxRetriesOpt = Annotated[
    int, typer.Option(min=0, max=100, help="times a failed job is run again")
]
MAX_RETRIES_DEFAULT = DEFAULT_MAX_RETRIES
