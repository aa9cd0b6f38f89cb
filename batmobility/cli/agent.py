"""``batmobility agent`` (the program that runs on the drone) and ``batmobility replay``."""

from __future__ import annotations

import logging
import signal
import threading
import time
from pathlib import Path
from typing import Annotated

import typer

from batmobility.cli.bench import bench_group
from onboard_agent.paths import CONFIGS


def agent_command(
    config: Annotated[Path, typer.Option(help="agent settings TOML")] = CONFIGS / "agent.toml",
    duration: Annotated[
        float | None, typer.Option(help="stop after this many seconds (default: until Ctrl-C)")
    ] = None,
    wait_px4: Annotated[float, typer.Option(help="seconds to wait for PX4's heartbeat")] = 10.0,
) -> None:
    """Run the onboard agent: radars -> flow/altitude to PX4, obstacles -> avoidance.

    Everything comes from one validated TOML (sources, profile, MAVLink connection, limits,
    failsafes, ground station URL; the station token from the environment variable named by
    groundstation.token_env). Prints a status line every 5 s; Ctrl-C stops cleanly.
    """
    from onboard_agent.flight.params import setup_problems
    from onboard_agent.runtime.agent import Agent
    from onboard_agent.runtime.config import load_agent_config
    from onboard_agent.sim.radar.source import open_source

    cfg = load_agent_config(config)
    logging.basicConfig(level=cfg.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    agent = Agent(cfg, open_url=open_source).start(wait_px4)
    if agent.stack.link.up:
        for problem in setup_problems(agent.stack.params, agent.profile):
            typer.echo(f"check: {problem}")
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    t0 = time.monotonic()
    try:
        while not stop.wait(5.0):
            c = agent.counters.values
            lat = agent.latency_summary()
            typer.echo(
                f"[{time.monotonic() - t0:6.0f} s] {agent.profile.name} "
                f"frames {c['down_frames']} valid {c['down_valid']} late {c['down_late']} "
                f"p99 {lat.get('p99_ms', float('nan')):.2f} ms "
                f"px4 {'up' if agent.stack.link.up else 'DOWN'} "
                f"gs {'up' if agent.gs and agent.gs.connected else 'down'}"
            )
            if duration is not None and time.monotonic() - t0 >= duration:
                break
    finally:
        agent.stop()


def replay_command(
    capture: Annotated[str, typer.Argument(
        help="capture folder (architecture.md 4.3), ROS bag (FILE.bag, ROS 2 bag folder) or "
             "replay://PATH?cfg=...&topic=... (docs/radar-io.md)")],
    out: Annotated[Path, typer.Option(help="CSV to write (one row per update)")],
    profile: Annotated[
        str | None, typer.Option(help="profile name or .toml; default from capture.toml")
    ] = None,
    models: Annotated[Path | None, typer.Option(help="folder with the ONNX models")] = None,
) -> None:
    """Run the agent's perception pipeline over a recording and write predictions.

    Role down: frame,t,vx,vy,flow_x,flow_y,altitude,quality; role front:
    frame,t,p_left,p_center,p_right. The code is exactly what the agent runs in flight.
    """
    from onboard_agent.runtime.replay import replay_capture

    s = replay_capture(capture, out, profile, models)
    typer.echo(f"wrote {out}: {s.frames} {s.role} frames with profile {s.profile}, "
               f"{s.valid} valid updates, {s.gappy} gappy frames")
    for kind, n in s.health.items():
        typer.echo(f"input health: {n} frames refused for {kind} (quality 0)")


def evaluate_replay_command(
    pred: Annotated[Path, typer.Argument(help="CSV written by `batmobility replay`")],
    truth: Annotated[Path, typer.Argument(help="truth.csv of a simulated capture folder")],
) -> None:
    """Score replay predictions against ground truth (median / mean absolute flow error per
    axis for the downward radar, per-sector accuracy for the forward radar)."""
    from onboard_agent.runtime.replay import score_replay

    for k, v in score_replay(pred, truth).items():
        typer.echo(f"{k:16s} {v:.4f}")


def bench_agent_command(
    profile: Annotated[str, typer.Option(help="profile to run")] = "50hz",
    seconds: Annotated[float, typer.Option(min=5, max=3600, help="measured window")] = 60.0,
    browsers: Annotated[int, typer.Option(min=0, max=100, help="dashboard clients")] = 10,
    models: Annotated[Path | None, typer.Option(help="folder with the ONNX models")] = None,
) -> None:
    """The agent at full rate: replayed raw frames of both radars through the DCA1000
    emulators, simulated PX4, a ground station with dashboard clients. Reports late and lost
    updates, end-to-end latency p50/p99, CPU per core and memory (use --seconds 600 for the
    soak); the pipeline is compared with the plain reference DSP on the same frames."""
    from batmobility.bench.agent import report, run_agent_bench

    typer.echo(report(run_agent_bench(profile, seconds, browsers, models_dir=models)))


def register(app: typer.Typer) -> None:
    app.command("agent")(agent_command)
    app.command("replay")(replay_command)
    bench_group(app).command("agent")(bench_agent_command)
    from batmobility.cli.train import evaluate_app

    evaluate_app.command("replay")(evaluate_replay_command)
