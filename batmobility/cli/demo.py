"""``batmobility demo``: fly the whole system in simulation (see :mod:`batmobility.demo`)."""

from __future__ import annotations

import shlex
import signal
import sys
import threading
import time
import webbrowser
from pathlib import Path
from typing import Annotated, Any

import typer

from batmobility.cli.scale_options import (
    MAX_RETRIES_DEFAULT,
    MaxRetriesOpt,
    RayAddressOpt,
    WorkersOpt,
)
from onboard_agent.errors import UserError
from onboard_agent.flight.arming import arming_hints, readiness_hints
from onboard_agent.flight.params import setup_problems


def demo_command(
    profile: Annotated[str, typer.Option(help="15hz, 30hz, 40hz or 50hz")] = "40hz",
    floor: Annotated[str, typer.Option(help="floor surface (carpet, polished_floor, ...)")] = (
        "carpet"
    ),
    mission: Annotated[
        Path | None, typer.Option(help="mission TOML/JSON (default: loiter + explore + land); "
                                  "'none': no mission, the vehicle waits on the ground for "
                                  "missions from the dashboard")
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option(help="fly this many seconds, land, print the summary and exit"),
    ] = None,
    headless: Annotated[bool, typer.Option(help="do not open a browser")] = False,
    port: Annotated[int, typer.Option(help="ground-station HTTP port")] = 8000,
    seed: Annotated[int, typer.Option(help="world seed")] = 0,
    no_viser: Annotated[bool, typer.Option("--no-viser", help="no 3D view")] = False,
    models: Annotated[Path | None, typer.Option(help="folder with the ONNX models")] = None,
    px4: Annotated[str | None, typer.Option(
        help="fly a real PX4 SITL (SIH) instead of the built-in vehicle, e.g. "
        "udpin:0.0.0.0:14540; radars follow SIH's HIL_STATE_QUATERNION (docs/px4.md)")] = None,
    px4_truth: Annotated[str, typer.Option(
        help="where SIH sends HIL_STATE_QUATERNION")] = "udpin:127.0.0.1:19410",
) -> None:
    """Start the simulated arena, radars (through DCA1000 emulators), PX4, the onboard agent
    and the ground station; fly a mission with avoidance; print the dashboard URL.

    Ctrl-C stops everything cleanly. With --duration the run ends by itself with a summary
    (distance flown, collisions, minimum clearance, dropped updates, loiter deviation).
    With --mission none nothing flies until a mission comes from the dashboard; the demo runs
    until Ctrl-C (or --duration s) whatever those missions do.
    """
    from batmobility.demo import default_mission, start_demo
    from batmobility.estimate_drift import EstimateDrift
    from onboard_agent.flight.mission import load_mission

    total = duration if duration is not None else 120.0
    idle = mission is not None and str(mission) == "none"
    data: dict[str, Any] | None = None
    if not idle and mission is None:
        data = default_mission(total)  # checked before anything starts
    demo = start_demo(profile, floor, port, seed, viser=not no_viser, models_dir=models,
                      px4=px4, px4_truth=px4_truth)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    agent = demo.agent
    try:
        typer.echo(f"dashboard: {demo.url}")
        typer.echo("tokens: " + ", ".join(f"{k}={v}" for k, v in demo.tokens.items()))
        if px4 is not None:
            for problem in setup_problems(agent.stack.params, agent.profile):
                typer.echo(f"check: {problem}")
        if not headless:
            webbrowser.open(demo.url)
        if mission is not None and not idle:
            data = load_mission(mission, agent.profile.down.v_max_m_s).model_dump(mode="json")
        if data is not None:
            agent.missions.upload("demo", data)
            agent.missions.start()
        else:
            typer.echo("no mission: upload and start one from the dashboard (Ctrl-C ends)")
        t0 = time.monotonic()
        last_print = 0.0
        hover_started: float | None = None
        hover_done = False
        drift = EstimateDrift()
        while not stop.wait(0.2):
            ex = agent.missions.executor
            tr = demo.world.query()
            demo.publish_truth(tr)
            est = agent.stack.telemetry.state
            drift.add((tr["position"][0], tr["position"][1]), (est.x, est.y), tr["altitude_m"])
            if data is not None and ex is not None and ex.step == 1 and hover_started is None:
                hover_started = tr["t"] + 2.0  # let the take-off transient settle
            if ex is not None and ex.step >= 2 and hover_started is not None and not hover_done:
                demo.world.set_hover_window(hover_started, tr["t"])
                hover_done = True
            now = time.monotonic() - t0
            if now - last_print >= 5.0:
                last_print = now
                c = agent.counters.values
                n, e, _ = tr["position"]
                typer.echo(f"[{now:5.0f} s] step {ex.step if ex else -1} {ex.state if ex else ''}"
                           f" pos ({n:+.2f}, {e:+.2f}) alt {tr['altitude_m']:.2f} m  "
                           f"flow updates {c['down_updates']} late {c['down_late']}")
            if data is not None and ex is not None and not agent.missions.active:
                break
            if duration is not None and now > duration + (0 if idle else 30):
                break
        if agent.stack.telemetry.state.in_air:
            typer.echo("landing before the demo ends: the radars keep feeding PX4 until it "
                       "is on the ground (Ctrl-C quits at once)")
            stop.clear()
            typer.echo(f"landing: {demo.land_before_closing(stop)}")
    except UserError:
        raise
    finally:
        summary = demo.world.summary()
        c = dict(agent.counters.values)
        lat = agent.latency_summary()
        demo.close()
    typer.echo("\n=== demo summary ===")
    typer.echo(f"profile           {demo.profile.name}, floor {floor}")
    ex = agent.missions.executor
    typer.echo(f"mission           {ex.state if ex else 'not started'}")
    typer.echo(f"distance flown    {summary['distance_m']:.2f} m")
    typer.echo(f"collisions        {summary['collisions']:.0f}")
    typer.echo(f"min clearance     {summary['min_clearance_m']:.2f} m")
    typer.echo(f"flow updates      {c['down_updates']} ({c['down_valid']} valid), late "
               f"{c['down_late']}, gappy frames {c['down_gappy']}")
    if lat:
        typer.echo(f"latency           p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms "
                   "(frame complete -> MAVLink sent)")
    if "loiter_median_m" in summary and data is not None:
        typer.echo(f"loiter deviation  median {summary['loiter_median_m']:.3f} m, p95 "
                   f"{summary['loiter_p95_m']:.3f} m")
        typer.echo(f"hover height      {summary['hover_height_m']:.3f} m (true, asked "
                   f"{data['steps'][0]['altitude_m']:g} m)")
    d = drift.summary()
    if d:
        typer.echo(f"estimate vs truth path {d['true_path_m']:.2f} m, estimate/true "
                   f"{d['path_ratio']:.3f}, scale {d['scale']:.3f}, error max "
                   f"{d['max_error_m']:.3f} m, final "
                   f"{d['final_error_m']:.3f} m ({d['drift_pct']:.1f} % of the path)")
    done = agent.missions.executor
    if done is not None and done.state == "failed":
        failed = next((e.message for e in reversed(done.events) if e.kind == "failed"), "")
        state = agent.stack.telemetry.state
        hints = arming_hints(state.statustext) or readiness_hints(state)
        typer.echo(f"mission failed: {failed}")
        for hint in hints:
            typer.echo(f"check: {hint}")


def evaluate_flight_command(
    out: Annotated[Path, typer.Option(help="folder for report.md, results.json, plots")] = Path(
        "data/eval/flight"),
    profile: Annotated[list[str] | None, typer.Option(
        help="profiles (repeat): loiter runs, and the segment missions; 'auto' = the adaptive "
        "policy (segment missions only)")] = None,
    missions: Annotated[int, typer.Option(min=0, max=200, help="seeded arena missions")] = 20,
    hold: Annotated[float, typer.Option(min=5, max=300, help="loiter hold, s")] = 20.0,
    mission_seconds: Annotated[float, typer.Option(min=5, max=600, help="explore, s")] = 30.0,
    models: Annotated[Path | None, typer.Option(help="folder with the ONNX models")] = None,
    segment_seeds: Annotated[int, typer.Option(
        min=0, max=50, help="seeds of the hover / slow / fast cruise mission per profile and "
        "floor (fixed profiles vs auto)")] = 0,
    floor: Annotated[list[str] | None, typer.Option(
        help="floors of the segment missions (repeat; default carpet and wood)")] = None,
    loiter: Annotated[bool, typer.Option(help="loiter runs per fixed profile")] = True,
    switch: Annotated[bool, typer.Option(help="the 40 -> 50 Hz switch in hover")] = True,
    cpus: Annotated[float | None, typer.Option(
        min=0.5, max=64, help="CPUs one flight asks for (default 1 in lockstep, 2 real time)")]
    = None,
    lockstep: Annotated[bool, typer.Option(
        "--lockstep/--realtime",
        help="fly in simulated time, one thread at a time: the same numbers for the same "
        "seeds on any computer and load (the switch stays real time); "
        "--realtime: the demo's real-time stack")] = True,
    cpu_load: Annotated[int, typer.Option(
        min=0, max=64, help="busy processes beside each real-time flight (a loaded companion "
        "computer: late updates, which the auto policy reads); needs --realtime")] = 0,
    workers: WorkersOpt = None,
    ray_address: RayAddressOpt = None,
    max_retries: MaxRetriesOpt = MAX_RETRIES_DEFAULT,
) -> None:
    """Closed-loop flight evaluation in the simulated arena: loiter per profile, deviation
    vs update rate, seeded explore missions with avoidance, a profile switch in hover.
    Lockstep (simulated time) by default, --realtime for the demo's real-time stack. Writes
    a markdown report with plots. Every flight is one job (a Ray task asking for --cpus
    CPUs; a cluster runs one per slot)."""
    from batmobility.evaluate_flight import evaluate_flight
    from batmobility.scale import open_runner
    from onboard_agent.radar.profile import available_profiles
    from onboard_agent.sim.radar.materials import SURFACES

    profiles = profile or ["15hz", "30hz", "40hz", "50hz"]
    unknown = [p for p in profiles if p != "auto" and p not in available_profiles()]
    if unknown:
        raise typer.BadParameter(f"unknown profile(s) {', '.join(unknown)}; known: "
                                 f"{', '.join(available_profiles())}, auto", param_hint="--profile")
    if cpu_load and lockstep:
        raise typer.BadParameter("a lockstep flight's simulated time does not see the "
                                 "computer: add --realtime", param_hint="--cpu-load")
    floors = tuple(floor or ["carpet", "wood"])
    bad = [f for f in floors if f not in SURFACES]
    if bad:
        raise typer.BadParameter(f"unknown floor(s) {', '.join(bad)}; known: "
                                 f"{', '.join(SURFACES)}", param_hint="--floor")
    with open_runner(ray_address, workers, max_retries) as runner:
        evaluate_flight(out, profiles, missions, hold, mission_seconds, models,
                        progress=typer.echo, segment_seeds=segment_seeds, floors=floors,
                        loiter_runs=loiter, switch_run=switch,
                        command=shlex.join(["batmobility", *sys.argv[1:]]), runner=runner,
                        cpus=cpus, lockstep=lockstep, cpu_load=cpu_load)
    typer.echo(f"report: {out / 'report.md'}")


def register(app: typer.Typer) -> None:
    app.command("demo")(demo_command)
    from batmobility.cli.train import evaluate_app

    evaluate_app.command("flight")(evaluate_flight_command)
