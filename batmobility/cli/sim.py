"""``batmobility sim`` (a simulated capture folder) and ``batmobility dataset make``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from batmobility.cli.scale_options import (
    MAX_RETRIES_DEFAULT,
    MaxRetriesOpt,
    RayAddressOpt,
    WorkersOpt,
)
from onboard_agent.errors import UserError
from onboard_agent.radar.profile import load_profile

dataset_app = typer.Typer(help="Training datasets from the radar simulator.",
                          no_args_is_help=True)


def sim(
    out: Annotated[Path, typer.Option("--out", help="capture folder to create (new or empty)")],
    profile: Annotated[str, typer.Option(help="profile name or TOML path")] = "40hz",
    radar: Annotated[str, typer.Option(help="down | front")] = "down",
    scene: Annotated[str, typer.Option(help="down: a surface (carpet, metal...); front: a "
                                            "layout (wall, panel, people, furniture, "
                                            "corridor, open)")] = "carpet",
    seconds: Annotated[float, typer.Option(help="capture length, s", min=0.05, max=3600)] = 5.0,
    motion: Annotated[str, typer.Option(help="sweep | hover | steps | turns | still")] = "sweep",
    seed: Annotated[int, typer.Option(help="random seed", min=0)] = 0,
    altitude: Annotated[float | None, typer.Option(help="height above the floor, m")] = None,
    material: Annotated[str | None, typer.Option(help="front panel material")] = None,
) -> None:
    """Simulate one radar over a scene and write a capture folder (architecture.md 4.3) that
    replays through the radar I/O path (`batmobility replay`)."""
    from urllib.parse import parse_qsl

    from tqdm import tqdm

    from onboard_agent.radar.recording import record
    from onboard_agent.sim.radar.catalog import DOWN_SCENES, FRONT_SCENES, SceneOptions, build_sim
    from onboard_agent.sim.radar.simulator import TRUTH_NAME, write_truth_csv
    from onboard_agent.sim.radar.source import open_source

    if radar not in ("down", "front"):
        raise UserError(f"--radar {radar!r}: must be 'down' or 'front'")
    names = DOWN_SCENES if radar == "down" else FRONT_SCENES
    if scene not in names:
        raise UserError(f"--scene {scene!r} is not a {radar} scene; choose from "
                        f"{', '.join(names)}")
    prof = load_profile(profile)
    query = f"profile={profile}&role={radar}&motion={motion}&seed={seed}&seconds={seconds + 1}"
    if altitude is not None:
        query += f"&altitude={altitude}"
    if material is not None:
        query += f"&material={material}"
    src = open_source(f"sim://{scene}?{query}")
    n = max(1, int(seconds * prof.update_rate_hz))
    with tqdm(total=n, desc=f"sim {radar} {scene}", unit="frame") as bar:
        writer = record(src, out, max_frames=n, notes=f"simulated: scene {scene}, motion "
                        f"{motion}, seed {seed}", on_frame=lambda _: bar.update())
    opts = SceneOptions.parse(dict(parse_qsl(query)))
    write_truth_csv(build_sim(scene, prof.radar(radar), radar, opts), writer.frames,
                    out / TRUTH_NAME)
    print(f"wrote {writer.frames} frames to {out} (ground truth in {TRUTH_NAME})")


@dataset_app.command("make")
def make(
    profile: Annotated[str, typer.Option(help="profile name")] = "40hz",
    root: Annotated[Path, typer.Option(help="dataset root folder")] = Path("data"),
    seed: Annotated[int, typer.Option(help="random seed", min=0)] = 0,
    kind: Annotated[str, typer.Option(help="flow | collision | both")] = "both",
    flow_train: Annotated[int, typer.Option(min=1, max=200000)] = 2400,
    flow_val: Annotated[int, typer.Option(min=1, max=200000)] = 1600,
    flow_test: Annotated[int, typer.Option(min=1, max=200000)] = 800,
    collision_frames: Annotated[int, typer.Option(min=1, max=200000,
                                                  help="train+val frames")] = 2000,
    collision_test_frames: Annotated[int, typer.Option(min=1, max=200000)] = 500,
    physics: Annotated[str, typer.Option(
        help="nominal (the simulator as documented) or wide (every scene, vehicle and "
             "radar-unit quantity drawn per job from the spans of docs/simulator.md "
             "'Physics variation')")] = "nominal",
    workers: WorkersOpt = None,
    ray_address: RayAddressOpt = None,
    max_retries: MaxRetriesOpt = MAX_RETRIES_DEFAULT,
) -> None:
    """Write <root>/flow_<profile>/ and/or <root>/collision_<profile>/ (resumable: a rerun
    keeps the finished shards). Jobs run as Ray tasks (locally, or on --ray-address; --root
    must then be a path every node sees only if other commands read it there: the shards are
    written by this process)."""
    from batmobility.scale import open_runner
    from onboard_agent.sim.datasets.dataset import DatasetSizes, make_collision, make_flow

    if kind not in ("flow", "collision", "both"):
        raise UserError(f"--kind {kind!r}: must be flow, collision or both")
    prof = load_profile(profile)
    sizes = DatasetSizes(flow_train, flow_val, flow_test, collision_frames,
                         collision_test_frames)
    with open_runner(ray_address, workers, max_retries) as runner:
        if kind in ("flow", "both"):
            make_flow(root, prof, seed, sizes, runner=runner, physics=physics)
        if kind in ("collision", "both"):
            make_collision(root, prof, seed, sizes, runner=runner, physics=physics)


@dataset_app.command("merge")
def merge(
    sources: Annotated[list[Path], typer.Argument(help="dataset roots to join (two or more)")],
    out: Annotated[Path, typer.Option(help="root of the merged dataset")],
    profile: Annotated[str, typer.Option(help="profile name")] = "40hz",
    kind: Annotated[str, typer.Option(help="flow | collision")] = "collision",
) -> None:
    """Join <root>/<kind>_<profile>/ of several roots split by split into --out, e.g. a
    second seed's collision dataset onto the first: the data grows without regenerating it.

        batmobility dataset merge data_big/edges data_big/edges_s1 --out data_big/col2
    """
    from onboard_agent.sim.datasets.dataset import merge_datasets

    load_profile(profile)
    merge_datasets(sources, out, kind, profile)


def bench_sim(
    profile: Annotated[str, typer.Option(help="profile name")] = "40hz",
    frames: Annotated[int, typer.Option(min=10, help="timed frames per path")] = 50,
    ref_frames: Annotated[int, typer.Option(min=1, help="timed reference frames")] = 3,
    jobs: Annotated[int, typer.Option(min=1, help="dataset jobs timed per kind")] = 3,
    core: Annotated[int | None, typer.Option(help="CPU core to pin to (default: last)")] = None,
) -> None:
    """Simulator speed on one core: frames/s per board (dataset fidelity and adaptive closed
    loop), p50 / p99, ratio to the direct sample-by-sample reference, dataset samples/s."""
    import json

    from batmobility.cli.bench import default_core, run_pinned

    load_profile(profile)
    out = run_pinned("batmobility.bench.sim",
                     ["--profile", profile, "--frames", str(frames), "--ref-frames",
                      str(ref_frames), "--jobs", str(jobs)],
                     default_core() if core is None else core)
    r = json.loads(out)
    print(f"simulator benchmark, profile {r['profile']}, one core (#{r['core']}), numpy "
          f"{r['numpy']}, single-threaded BLAS")
    for role in ("down", "front"):
        x = r[role]
        print(f" {role:<5} {x['scatterers']:>5} scatterers: fast p50 {x['fast']['p50_ms']:.1f} ms "
              f"p99 {x['fast']['p99_ms']:.1f} ms ({x['fast']['frames_per_s']:.0f} frames/s); "
              f"direct reference p50 {x['reference']['p50_ms']:.0f} ms; ratio "
              f"{x['ratio_p50']:.0f}x")
    c = r["closed_loop"]
    print(f" closed loop (both radars, adaptive, {c['points']} floor points): p50 "
          f"{c['p50_ms']:.1f} ms p99 {c['p99_ms']:.1f} ms per {c['period_ms']:g} ms frame")
    for kind in ("flow", "collision"):
        d = r[f"dataset_{kind}"]
        print(f" dataset {kind}: {d['samples']} samples in {d['seconds']:.1f} s = "
              f"{d['samples_per_s']:.1f} samples/s per core")


def register(app: typer.Typer) -> None:
    from batmobility.cli.bench import bench_group

    app.command("sim")(sim)
    app.add_typer(dataset_app, name="dataset")
    bench_group(app).command("sim")(bench_sim)
