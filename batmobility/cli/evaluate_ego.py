"""``batmobility evaluate ego-motion``: the learned flow model vs the Doppler ego-motion
estimator on the same simulated frames.

Every run flies the simulated downward radar level at a constant velocity over one floor
(the byte-exact path: ClosedLoopRadars -> raw bytes -> CubeAssembler), and every frame goes
through the flight pipeline (:class:`~onboard_agent.runtime.pipeline.DownwardPipeline`: the
shipped flow model and, in ``DownUpdate.baseline``, the heatmap baseline) and through
:class:`~onboard_agent.dsp.ego_motion.EgoMotionEstimator` with the pipeline's altitude.
Per frame: ``|v_est - v_true|`` (m/s, horizontal) and the scale ``(v_est . v_true) /
|v_true|^2``; a table gives their medians per floor class x speed and per floor class x
height. The first frames, before the model's FIFO is full, are skipped for all three. The
simulator runs with a fixed floor density (``budget_ms=0``: 400 scatterers, not scaled to the
machine's render time), so a rerun gives the same numbers.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

FLOORS: dict[str, tuple[str, ...]] = {
    "rough": ("carpet", "asphalt"),
    "moderate": ("tile", "wood"),
    "smooth": ("polished_floor", "metal"),
}
SPEEDS_M_S = (0.15, 0.3, 0.5)
HEIGHTS_M = (0.5, 1.0, 2.0)
DIRECTIONS_DEG = (0.0, 90.0, 135.0, 30.0)  # +X, +Y, (-X, +Y) diagonal, 30 deg off +X
# (array frame = NED here)
ESTIMATORS = ("model", "baseline", "ego")


@dataclass
class Cell:
    """Per-frame errors and scales of one table cell, per estimator; ego invalid count."""

    err: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in ESTIMATORS})
    scale: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in ESTIMATORS})
    frames: int = 0
    ego_invalid: int = 0

    def add(self, name: str, est: tuple[float, float], v: tuple[float, float]) -> None:
        if not (math.isfinite(est[0]) and math.isfinite(est[1])):
            return
        speed2 = v[0] ** 2 + v[1] ** 2
        self.err[name].append(math.hypot(est[0] - v[0], est[1] - v[1]))
        self.scale[name].append((est[0] * v[0] + est[1] * v[1]) / speed2)

    def summary(self) -> dict[str, float]:
        out: dict[str, float] = {"frames": self.frames,
                                 "ego_valid": 1.0 - self.ego_invalid / max(self.frames, 1)}
        for k in ESTIMATORS:
            out[f"{k}_err"] = float(np.median(self.err[k])) if self.err[k] else math.nan
            out[f"{k}_scale"] = float(np.median(self.scale[k])) if self.scale[k] else math.nan
        return out


def evaluate_ego_motion(profile_name: str, frames: int, seeds: int,
                        progress: bool = True, refine: int = 4) -> dict[str, dict[str, Cell]]:
    """Run every (floor, speed, height, direction, seed); cells keyed by table and row."""
    from onboard_agent.dsp.ego_motion import EgoMotionConfig, EgoMotionEstimator
    from onboard_agent.inference import flow_model
    from onboard_agent.radar.cube import CubeAssembler
    from onboard_agent.radar.profile import load_profile
    from onboard_agent.runtime.pipeline import DownwardPipeline, single_threaded_blas
    from onboard_agent.sim.px4.vehicle import TrueState
    from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars

    single_threaded_blas()
    prof = load_profile(profile_name).with_velocity("learned")  # the "model" column
    model = flow_model(prof)
    ego = EgoMotionEstimator(prof.down, EgoMotionConfig(refine_iterations=refine))
    period = prof.down.frame_period_ms / 1000
    skip = math.ceil(prof.fifo_loops / prof.down.loops_per_frame)
    tables: dict[str, dict[str, Cell]] = {"speed": {}, "height": {}}
    run = 0
    total = (sum(len(f) for f in FLOORS.values()) * len(SPEEDS_M_S) * len(HEIGHTS_M)
             * len(DIRECTIONS_DEG) * seeds)
    for klass, floors in FLOORS.items():
        for floor in floors:
            for speed in SPEEDS_M_S:
                for h in HEIGHTS_M:
                    for direction in DIRECTIONS_DEG:
                        for seed in range(seeds):
                            run += 1
                            a = math.radians(direction)
                            v = (speed * math.cos(a), speed * math.sin(a))
                            cells = [tables["speed"].setdefault(f"{klass}|{speed}", Cell()),
                                     tables["height"].setdefault(f"{klass}|{h}", Cell())]
                            # budget 0: fixed floor density, reproducible
                            world = ClosedLoopRadars(prof, floor, "open",
                                                     seed=1000 * run + seed, budget_ms=0.0)
                            pipe, asm = DownwardPipeline(prof, model), CubeAssembler(prof.down)
                            for k in range(frames + skip):
                                t = k * period
                                state = TrueState(t, (v[0] * t, v[1] * t, -h), (*v, 0.0),
                                                  0.0, 0.0, 0.0, 0.0, True)
                                down, _ = world.step(state)
                                frame = asm.frame_bytes(down, k)
                                u = pipe.process(frame)
                                alt = u.altitude if math.isfinite(u.altitude) else None
                                e = ego.estimate_frame(frame, alt)
                                if k < skip:
                                    continue
                                for c in cells:
                                    c.frames += 1
                                    c.ego_invalid += not e.valid
                                    c.add("model", (u.vx, u.vy), v)
                                    if u.baseline is not None:
                                        c.add("baseline", u.baseline, v)
                                    c.add("ego", (e.vx, e.vy), v)
                            if progress:
                                typer.echo(f"[{run}/{total}] {floor} {speed} m/s {h} m "
                                           f"{direction:g} deg", err=True)
    return tables


def format_tables(tables: dict[str, dict[str, Cell]]) -> str:
    """Markdown tables: median |error| (m/s) and median scale per estimator."""
    lines = []
    for name, rows in tables.items():
        lines.append(f"\n| class | {name} | model err | model scale | baseline err | "
                     "baseline scale | ego err | ego scale | ego valid |")
        lines.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for key, cell in rows.items():
            klass, value = key.split("|")
            s = cell.summary()
            lines.append(
                f"| {klass} | {value} | {s['model_err']:.3f} | {s['model_scale']:.3f} | "
                f"{s['baseline_err']:.3f} | {s['baseline_scale']:.3f} | {s['ego_err']:.3f} | "
                f"{s['ego_scale']:.3f} | {s['ego_valid']:.0%} |")
    return "\n".join(lines)


def ego_motion_command(
    profile: Annotated[str, typer.Option("--profile", "-p", help="profile name")] = "40hz",
    frames: Annotated[int, typer.Option(min=1, help="scored frames per run")] = 12,
    seeds: Annotated[int, typer.Option(min=1, help="scenes per (floor, speed, height, "
                                       "direction)")] = 1,
    out: Annotated[Path | None, typer.Option(help="also write the medians as JSON")] = None,
    refine: Annotated[int, typer.Option(min=0, help="EgoMotionConfig.refine_iterations "
                                        "(per-cell peak refinement; 0 = off)")] = 4,
) -> None:
    """Learned flow model vs heatmap baseline vs Doppler ego-motion on the same simulated
    frames: median |velocity error| (m/s) and median scale (estimate / true along the
    motion) per floor class (rough: carpet, asphalt; moderate: tile, wood; smooth:
    polished_floor, metal) x speed (0.15, 0.3, 0.5 m/s) and x height (0.5, 1, 2 m); runs
    along +X, +Y and the (-X, +Y) diagonal."""
    tables = evaluate_ego_motion(profile, frames, seeds, refine=refine)
    typer.echo(format_tables(tables))
    if out is not None:
        data = {t: {k: c.summary() for k, c in rows.items()} for t, rows in tables.items()}
        out.write_text(json.dumps(data, indent=1))


def register(app: typer.Typer) -> None:
    from batmobility.cli.train import evaluate_app

    evaluate_app.command("ego-motion")(ego_motion_command)
