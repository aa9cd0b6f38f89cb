"""``batmobility train`` (flow + collision networks), ``evaluate`` (report) and ``sweep``
(the paper's Table 2 grid).

torch is imported only when a command needs it (training, --dry-run), never at CLI start-up.
"""

from __future__ import annotations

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
from onboard_agent.learn.data import DEFAULT_ROOT, collision_dir, flow_dir
from onboard_agent.paths import (
    COLLISION_MODEL_NAME,
    MODELS,
    collision_model_file,
    flow_model_file,
    flow_model_name,
)
from onboard_agent.radar.profile import available_profiles, load_profile

COLLISION_DATA_PROFILE = "40hz"  # the paper's flight profile; forward radar is the same in all

ProfileOpt = Annotated[
    list[str] | None, typer.Option("--profile", "-p", help="profile(s) to train (repeatable)")
]
DataOpt = Annotated[Path, typer.Option("--data", help="dataset root (flow_<p>/, collision_<p>/)")]
CollisionDataOpt = Annotated[
    str, typer.Option(help="profile whose collision_<p>/ dataset trains / scores the model")
]
DeviceOpt = Annotated[
    str, typer.Option(help="auto (CUDA when torch sees a GPU, else CPU) | cpu | cuda")
]


def _need_torch() -> None:
    """torch is an optional extra (training only); say how to get it instead of a traceback."""
    try:
        import torch  # noqa: F401
    except ImportError:
        raise UserError(
            "training needs torch, which is not installed: "
            "`.venv/bin/pip install torch==2.13.0 onnx` (the `train` extra)"
        ) from None


def _dry_run(profiles: list[str]) -> None:
    from onboard_agent.learn.models import (
        COLLISION_DEFAULT_ARCH,
        STAGE_BLOCKS,
        build_collision_model,
        build_flow_model,
        flops,
        parameter_count,
    )

    print(f"{'model':<22}{'arch':<10}{'input':<14}{'params':>12}{'MFLOPs':>10}{'fp32 MB':>9}")

    def row(label: str, arch: str, shape: tuple[int, int, int], collision: bool) -> None:
        m = build_collision_model(arch) if collision else build_flow_model(arch)
        n = parameter_count(m)
        print(f"{label:<22}{arch:<10}{'x'.join(map(str, shape)):<14}{n:>12,}"
              f"{flops(m, shape) / 1e6:>10.2f}{n * 4 / 2**20:>9.2f}")

    for name in profiles:
        p = load_profile(name)
        row(flow_model_name(name), p.model, p.heatmap_shape, False)
    from onboard_agent.dsp.capon import collision_input_shape

    crop = collision_input_shape(load_profile(COLLISION_DATA_PROFILE))
    row(COLLISION_MODEL_NAME, COLLISION_DEFAULT_ARCH, crop, True)
    print("\nall flow architectures at 2x24x24:")
    for arch in STAGE_BLOCKS:
        row(f"  {arch}", arch, (2, 24, 24), False)


def train_command(
    profile: ProfileOpt = None,
    all_: Annotated[bool, typer.Option("--all", help="all four profiles + collision")] = False,
    collision: Annotated[bool, typer.Option("--collision", help="train the collision model")]
    = False,
    collision_data: CollisionDataOpt = COLLISION_DATA_PROFILE,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print params and FLOPs only")]
    = False,
    data: DataOpt = DEFAULT_ROOT,
    runs: Annotated[Path, typer.Option(help="where run folders go")] = Path("data/runs"),
    epochs: Annotated[int | None, typer.Option(help="max epochs (flow 60, collision 20)")]
    = None,
    batch_size: Annotated[int, typer.Option(help="batch size (paper: 128)")] = 128,
    lr: Annotated[float, typer.Option(help="Adam learning rate (paper: 1e-4)")] = 1e-4,
    lr_plateau: Annotated[float, typer.Option(help="lr factor after 4 flat epochs (0: off)")]
    = 0.0,
    loss: Annotated[str, typer.Option(help="flow loss: velocity (m/s) or flow (arctan v/h)")]
    = "velocity",
    patience: Annotated[int | None, typer.Option(help="early-stop patience, epochs")] = None,
    augment: Annotated[bool, typer.Option(help="flow: mirror angle columns + negate velocity "
                                          "(off: TDM breaks the mirror symmetry); collision: "
                                          "random gain -8..+3 dB per crop")] = False,
    mirror: Annotated[bool, typer.Option(help="collision: mirror each crop's angle columns "
                                         "with p = 0.5")] = False,
    weight_decay: Annotated[float, typer.Option(help="AdamW decoupled weight decay (0: Adam)")]
    = 0.0,
    seed: Annotated[int, typer.Option(help="torch / shuffling seed")] = 1,
    threads: Annotated[int, typer.Option(help="torch threads per model (CPUs per task)")] = 1,
    time_budget: Annotated[float, typer.Option(help="wall-clock cap per model, s")] = 420.0,
    ship: Annotated[bool, typer.Option("--ship", help="copy to --models + write model card")]
    = False,
    models: Annotated[Path, typer.Option(help="where --ship puts models")] = MODELS,
    device: DeviceOpt = "auto",
    workers: WorkersOpt = None,
    ray_address: RayAddressOpt = None,
    max_retries: MaxRetriesOpt = MAX_RETRIES_DEFAULT,
) -> None:
    """Train flow models (one per profile) and the collision model with the paper's recipe.

    Each model is one job (a Ray task with --threads CPUs, and a GPU with --device auto when
    the cluster has one); several train at once (--workers). On a cluster --data and --runs
    must be paths every node sees."""
    names = available_profiles() if all_ else list(profile or [])
    for n in names:
        load_profile(n)  # unknown profile -> clear error before any work
    do_collision = collision or all_
    if dry_run:
        _need_torch()
        _dry_run(names or available_profiles())
        return
    if not names and not do_collision:
        raise UserError("train: name --profile P (repeatable), --collision or --all")
    if mirror and not do_collision:
        raise UserError("--mirror: collision only; add --collision (flow's --augment mirrors "
                        "the angle columns and negates the velocity)")
    for n in names:
        if not flow_dir(data, n).exists():
            raise UserError(f"{flow_dir(data, n)}: no flow dataset for profile {n}; "
                            f"generate it with `batmobility dataset make --profile {n}`")
    if do_collision and not collision_dir(data, collision_data).exists():
        raise UserError(f"{collision_dir(data, collision_data)}: no collision dataset; "
                        f"generate it with `batmobility dataset make --profile "
                        f"{collision_data}`")
    _need_torch()
    from batmobility.scale import open_runner
    from onboard_agent.inference import collision_model, flow_model
    from onboard_agent.jobs import collect
    from onboard_agent.learn.data import load_collision_split, load_flow_split
    from onboard_agent.learn.evaluate import (
        collision_table_md,
        evaluate_collision,
        evaluate_flow,
        flow_table_md,
    )
    from onboard_agent.learn.models import build_collision_model, build_flow_model, parameter_count
    from onboard_agent.learn.ship import ship as ship_run
    from onboard_agent.learn.train import TrainConfig, train

    # absolute paths: a worker's working folder need not be the driver's
    common: dict[str, Any] = {
        "data_root": data.resolve(), "runs_root": runs.resolve(), "batch_size": batch_size,
        "lr": lr, "seed": seed, "threads": threads, "time_budget_s": time_budget,
        "lr_plateau": lr_plateau, "weight_decay": weight_decay, "device": device, "progress": False,
    }
    if epochs is not None:
        common["epochs"] = epochs
    if patience is not None:
        common["patience"] = patience
    cfgs = [TrainConfig(**{**common, "task": "flow", "profile": n,
                           "arch": load_profile(n).model, "loss": loss, "augment": augment})
            for n in names]
    if do_collision:
        cfgs.append(TrainConfig.collision_defaults(collision_data, augment=augment,
                                                   mirror=mirror, **common))
    with open_runner(ray_address, workers, max_retries) as runner:
        gpus = 1.0 if device != "cpu" and runner.gpus >= 1 else 0.0
        results = collect(runner, "train", train, [(c,) for c in cfgs], cpus=threads,
                          gpus=gpus)
    for n, res in zip(names, results, strict=False):
        print(f"{flow_model_name(n)}: best epoch {res.best_epoch}, val flow RMSE "
              f"{res.val_metric:.4f} rad/s, test "
              + ", ".join(f"{k} {v:.4f}" for k, v in res.test_metrics.items())
              + f" -> {res.run_dir}")
        if ship:
            params = parameter_count(build_flow_model(load_profile(n).model))
            ev = evaluate_flow(flow_model(load_profile(n), res.onnx_path),
                               load_flow_split(data, n, "test"))
            dst = ship_run(res.run_dir, flow_model_name(n), params, models, flow_table_md(ev))
            print(f"  shipped {dst}")
    if do_collision:
        cfg, res = cfgs[-1], results[-1]
        print(f"collision: best epoch {res.best_epoch}, val accuracy {res.val_metric:.4f}, "
              f"test accuracy {res.test_metrics.get('accuracy', float('nan')):.4f} "
              f"-> {res.run_dir}")
        if ship:
            params = parameter_count(build_collision_model(cfg.arch))
            cev = evaluate_collision(collision_model(res.onnx_path),
                                     load_collision_split(data, collision_data, "test"))
            dst = ship_run(res.run_dir, COLLISION_MODEL_NAME, params, models,
                           collision_table_md(cev))
            print(f"  shipped {dst}")


def evaluate_command(
    ctx: typer.Context,
    report: Annotated[Path | None, typer.Option(help="folder for report.md and figures")] = None,
    profile: ProfileOpt = None,
    data: DataOpt = DEFAULT_ROOT,
    models: Annotated[Path, typer.Option(help="folder with flow_<p>.onnx, collision.onnx")]
    = MODELS,
    split: Annotated[str, typer.Option(help="dataset split to score")] = "test",
    collision_data: CollisionDataOpt = COLLISION_DATA_PROFILE,
) -> None:
    """Score the ONNX models (and the physics baseline) on a dataset split; write a report.

    `batmobility evaluate flight` is the closed-loop flight evaluation instead.
    """
    if ctx.invoked_subcommand is not None:
        return
    if report is None:
        raise UserError("evaluate: --report DIR is required (or use `evaluate flight`)")
    from onboard_agent.inference import collision_model, flow_model
    from onboard_agent.learn.data import load_collision_split, load_flow_split
    from onboard_agent.learn.evaluate import evaluate_collision, evaluate_flow, write_report

    names = list(profile or [p for p in available_profiles() if flow_dir(data, p).exists()])
    flows = []
    for n in names:
        p = load_profile(n)
        ev = evaluate_flow(flow_model(p, flow_model_file(n, models)), load_flow_split(data, n,
                                                                                     split))
        flows.append(ev)
        t = ev.table()["all"]
        print(f"flow_{n}: median |err| x {t['model']['median_x']:.4f} y "
              f"{t['model']['median_y']:.4f} rad/s (baseline {t['baseline']['median_x']:.4f} / "
              f"{t['baseline']['median_y']:.4f})")
    coll = None
    cpath = collision_model_file(models)
    if cpath.exists() and collision_dir(data, collision_data).exists():
        coll = evaluate_collision(collision_model(cpath),
                                  load_collision_split(data, collision_data, split))
        print(f"collision: accuracy {coll.table()['all']['accuracy']:.4f}")
    if not flows and coll is None:
        raise UserError(f"evaluate: no dataset under {data} with a model under {models}")
    print(f"report: {write_report(report, flows, coll)}")


def sweep_command(
    data: DataOpt = DEFAULT_ROOT,
    out: Annotated[Path, typer.Option(help="folder for sweep.md and the runs")]
    = Path("data/sweep"),
    epochs: Annotated[int, typer.Option(help="max epochs per run")] = 30,
    time_budget: Annotated[float, typer.Option(help="wall-clock cap per run, s")] = 300.0,
    lr: Annotated[float, typer.Option(help="Adam learning rate (paper: 1e-4)")] = 1e-4,
    seed: Annotated[int, typer.Option(help="torch / shuffling seed")] = 1,
    threads: Annotated[int, typer.Option(help="torch threads per run (CPUs per task)")] = 1,
    device: DeviceOpt = "auto",
    workers: WorkersOpt = None,
    ray_address: RayAddressOpt = None,
    max_retries: MaxRetriesOpt = MAX_RETRIES_DEFAULT,
) -> None:
    """The paper's Table 2 grid: preprocessing variants of 15hz x (ResNet18, Mini), one job
    (Ray task) per grid cell."""
    _need_torch()
    from batmobility.scale import open_runner
    from onboard_agent.learn.sweep import run_sweep, write_variants

    tomls = write_variants(data)
    with open_runner(ray_address, workers, max_retries) as runner:
        overrides = {"epochs": epochs, "time_budget_s": time_budget, "lr": lr, "seed": seed,
                     "threads": threads, "device": device}
        md, missing = run_sweep(data.resolve(), out.resolve(), overrides, runner=runner)
    for name in missing:
        toml = next(p for p in tomls if p.stem == name)
        print(f"no dataset for {name}: make it with `batmobility dataset make --profile {toml}`")
    print(f"table: {md}")


def evaluate_visibility_command(
    out: Annotated[Path, typer.Option(help="folder for visibility.md and visibility.npz")] = Path(
        "data/eval/visibility"),
    jobs: Annotated[int, typer.Option(min=1, max=100_000, help="collision jobs (scenes of 4 "
                                      "frames)")] = 1200,
    seed: Annotated[int, typer.Option(min=0, help="generator seed of the scenes")] = 77,
    models: Annotated[Path, typer.Option(help="folder with collision.onnx")] = MODELS,
    workers: WorkersOpt = None,
    ray_address: RayAddressOpt = None,
    max_retries: MaxRetriesOpt = MAX_RETRIES_DEFAULT,
) -> None:
    """Detection rate of the collision model against each obstacle's own SNR in its sector.

    Renders the labelled obstacle of every obstacle crop alone with the frame's noise through
    the Capon processor (onboard_agent/sim/datasets/visibility.py) and tabulates, per material, the
    crops, the share detected and the detection rate per SNR band (1200 jobs: ~8 min on two
    cores).
    """
    import numpy as np

    from batmobility.scale import open_runner
    from onboard_agent.inference import collision_model
    from onboard_agent.learn.evaluate import collision_probabilities
    from onboard_agent.sim.datasets.visibility import VisibilityTable, measure_visibility

    profile = COLLISION_DATA_PROFILE
    model = collision_model(collision_model_file(models))
    with open_runner(ray_address, workers, max_retries) as runner:
        arrays = measure_visibility(profile, seed, jobs, runner=runner, progress=typer.echo)
    if arrays["crops"].shape[0] == 0:
        raise UserError(f"evaluate visibility: no obstacle crop in {jobs} jobs; use more")
    prob = collision_probabilities(model, arrays["crops"])
    table = VisibilityTable(arrays["material"], arrays["snr_db"], prob >= 0.5)
    out.mkdir(parents=True, exist_ok=True)
    saved = {k: v for k, v in arrays.items() if k != "crops"} | {"probability": prob}
    np.savez(out / "visibility.npz", **saved)  # type: ignore[arg-type]
    md = [f"# Collision model vs obstacle SNR ({profile}, generator seed {seed}, {jobs} jobs, "
          f"model {collision_model_file(models)})", "",
          "Cells: obstacle crops in the band: share detected (p >= 0.5).", "",
          *table.markdown(), ""]
    (out / "visibility.md").write_text("\n".join(md))
    typer.echo("\n".join(table.markdown()))
    typer.echo(f"report: {out / 'visibility.md'}")


evaluate_app = typer.Typer(invoke_without_command=True, no_args_is_help=False)


def register(app: typer.Typer) -> None:
    app.command("train")(train_command)
    evaluate_app.callback()(evaluate_command)
    evaluate_app.command("visibility")(evaluate_visibility_command)
    app.add_typer(evaluate_app, name="evaluate")
    app.command("sweep")(sweep_command)
