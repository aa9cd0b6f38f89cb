"""``batmobility evaluate held-out``: the downward estimates on physics the models were not
trained on.

Every held-out split of docs/models.md is another seed or surface of the same physics. Here
each condition differs from the training data by construction (``CONDITIONS``: heights
below the training range, a tilted floor, channel residuals three times the training spread,
a cluttered floor, a floor texture outside the training jitter); every run flies the
simulated downward radar level at a constant velocity over one held-out surface of each class
(asphalt, foam, polished floor: the flow test split), through the byte-exact path and the
flight pipeline: the shipped velocity (``gated``), the learned model alone (``learned``) and
the Doppler ego-motion alone (``ego``, NaN when it declines). Per frame after the FIFO is full:
the angular-flow error ``|v_est - v| / h`` (rad/s) and the quality the gated update sends to
PX4. The report gives the median error per condition and floor class, and, pooled over the
held-out conditions, the median error of the updates sent at quality >= 200 against those
at 1-99. Forward (``FORWARD_CONDITIONS``): the collision test scenes with channel residuals
3x the training spread, or with the scenes' facets at 0.3x density (training 0.7-1.3x), and
the collision model's decisions at p >= 0.5 per sector: accuracy, specificity (free sectors
called free) and recall per material and distance band.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, get_args

import numpy as np
import typer

from onboard_agent.radar.profile import VelocitySource

FLOORS: dict[str, str] = {"rough": "asphalt", "moderate": "foam", "smooth": "polished_floor"}
SPEEDS_M_S = (0.15, 0.4)
DIRECTIONS_DEG = (0.0, 135.0)
SENT: tuple[VelocitySource, ...] = get_args(VelocitySource)
"""The velocities the downward pipeline can send (``flow.velocity``)."""
ESTIMATES = (*SENT, "ego")


@dataclass(frozen=True)
class Physics:
    """One condition of the evaluation (units in the names)."""

    description: str
    heights_m: tuple[float, ...] = (0.6, 1.0, 2.0)
    tilt_deg: float = 0.0
    severity: float = 1.0
    clutter_objects: int | None = None
    texture_scale: float = 1.0  # Material.texture_db times this
    exponent_scale: float = 1.0  # Material.diffuse_exp times this
    wide: bool = False  # scene and radar unit drawn from sim.radar.variation's spans


CONDITIONS: dict[str, Physics] = {
    "nominal": Physics("as trained: level floor, 0.6 / 1 / 2 m, channel residuals 0.5 dB / 4 "
                       "deg rms, 0-6 clutter objects, texture and exponent jitter x0.5-1.5 / "
                       "x0.8-1.25"),
    "low": Physics("0.3 m above the floor (training heights start at 0.4 m)", heights_m=(0.3,)),
    "tilted": Physics("the floor tilted 10 deg (training floors are level)", tilt_deg=10.0),
    "miscalibrated": Physics("channel residuals 3x the training spread (1.5 dB / 12 deg rms)",
                             severity=3.0),
    "cluttered": Physics("20 clutter objects within 2.5 m (training: 0-6)", clutter_objects=20),
    "textured": Physics("floor texture 3x and angular exponent 0.5x the material's (outside "
                        "the training jitter)", texture_scale=3.0, exponent_scale=0.5),
    "varied": Physics("the spans of dataset make --physics wide (floor statistics, clutter, "
                      "tilt, leakage, multipath, antenna and receiver errors, receive gain "
                      "-20..+10 dB on signal and noise; no vibration): held out for "
                      "nominal-trained models, in the training range of wide-trained ones",
                      wide=True),
}


@dataclass
class HeldOutResult:
    """Per (condition, floor class): per-frame errors (rad/s) of each estimate, and the
    quality sent with the gated and the learned estimates."""

    errors: dict[tuple[str, str], dict[str, list[float]]] = field(default_factory=dict)
    quality: dict[tuple[str, str], dict[str, list[int]]] = field(default_factory=dict)

    def median(self, condition: str, estimate: str, klass: str | None = None) -> float:
        """Median error; NaN (a declined estimate) counts as infinitely wrong."""
        keys = [k for k in self.errors if k[0] == condition and klass in (None, k[1])]
        e = np.concatenate([np.asarray(self.errors[k][estimate]) for k in keys])
        return float(np.median(np.where(np.isnan(e), np.inf, e))) if e.size else math.nan

    def declined(self, condition: str, estimate: str) -> float:
        """Share of frames without an estimate."""
        keys = [k for k in self.errors if k[0] == condition]
        e = np.concatenate([np.asarray(self.errors[k][estimate]) for k in keys])
        return float(np.mean(np.isnan(e)))

    def sent(self, conditions: list[str], estimate: str = "gated"
             ) -> tuple[np.ndarray, np.ndarray]:
        """Errors (rad/s) and qualities of the updates of ``estimate`` sent over
        ``conditions`` (quality 0 is "invalid" to PX4, not sent as flow)."""
        keys = [k for k in self.errors if k[0] in conditions]
        e = np.concatenate([np.asarray(self.errors[k][estimate]) for k in keys])
        q = np.concatenate([np.asarray(self.quality[k][estimate]) for k in keys])
        ok = np.isfinite(e) & (q > 0)
        return e[ok], q[ok]

    def by_quality(self, conditions: list[str], estimate: str = "gated"
                   ) -> tuple[float, float, int, int]:
        """Median error of the updates sent at quality >= 200 and at 1..99 over
        ``conditions``, and their counts."""
        e, q = self.sent(conditions, estimate)
        hi, lo = e[q >= 200], e[q < 100]
        med = (float(np.median(hi)) if hi.size else math.nan,
               float(np.median(lo)) if lo.size else math.nan)
        return med[0], med[1], int(hi.size), int(lo.size)


def evaluate_held_out(profile_name: str, conditions: list[str], frames: int, seeds: int,
                      progress: bool = True, models: Path | None = None) -> HeldOutResult:
    """Fly every (condition, floor, height, speed, direction, seed); the flow model from
    ``models`` (a folder holding ``flow_<profile>.onnx``; default the shipped one)."""
    from tqdm import tqdm

    from onboard_agent.dsp.ego_motion import EgoMotionEstimator
    from onboard_agent.inference import flow_model
    from onboard_agent.radar.cube import CubeAssembler
    from onboard_agent.radar.profile import load_profile
    from onboard_agent.runtime.pipeline import DownwardPipeline
    from onboard_agent.sim.px4.vehicle import TrueState
    from onboard_agent.sim.radar import variation
    from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars
    from onboard_agent.sim.radar.scenes import make_down_scene

    prof = load_profile(profile_name)
    model = flow_model(prof, prof.model_file(models))
    period = prof.down.frame_period_ms / 1000
    skip = math.ceil(prof.fifo_loops / prof.down.loops_per_frame)
    runs = [(c, k, h, s, d, seed) for c in conditions for k in FLOORS
            for h in CONDITIONS[c].heights_m for s in SPEEDS_M_S for d in DIRECTIONS_DEG
            for seed in range(seeds)]
    out = HeldOutResult()
    for i, (cond, klass, h, speed, direction, seed) in enumerate(
            tqdm(runs, desc="held-out runs", unit="run", disable=not progress)):
        phys = CONDITIONS[cond]
        rng = np.random.default_rng([seed, i])
        imp = None
        if phys.wide:
            scene = variation.wide_down_scene(FLOORS[klass], rng, 400, (0.0, 0.0))
            imp = variation.wide_impairments(rng, prof.down)
        else:
            scene = make_down_scene(FLOORS[klass], rng, 400,
                                    clutter_objects=phys.clutter_objects)
        scene.surface = replace(scene.surface,
                                texture_db=scene.surface.texture_db * phys.texture_scale,
                                diffuse_exp=scene.surface.diffuse_exp * phys.exponent_scale)
        if not phys.wide:
            scene.tilt_rad = math.radians(phys.tilt_deg)
            scene.tilt_azimuth_rad = float(rng.uniform(0, 2 * math.pi))
        world = ClosedLoopRadars(prof, FLOORS[klass], "open", seed=10_000 + i, budget_ms=0.0,
                                 down_scene=scene, severity=phys.severity,
                                 down_impairments=imp)
        a = math.radians(direction)
        vx, vy = speed * math.cos(a), speed * math.sin(a)
        pipes = {v: DownwardPipeline(prof.with_velocity(v), model) for v in SENT}
        ego, asm = EgoMotionEstimator(prof.down), CubeAssembler(prof.down)
        errs = out.errors.setdefault((cond, klass), {e: [] for e in ESTIMATES})
        quality = out.quality.setdefault((cond, klass), {e: [] for e in SENT})
        for k in range(frames + skip):
            t = k * period
            state = TrueState(t, (vx * t, vy * t, -h), (vx, vy, 0.0), 0.0, 0.0, 0.0, 0.0, True)
            frame = asm.frame_bytes(world.step(state)[0], k)
            ups = {v: p.process(frame) for v, p in pipes.items()}
            alt = ups["gated"].altitude if math.isfinite(ups["gated"].altitude) else None
            e = ego.estimate_frame(frame, alt)
            if k < skip:
                continue
            estimates: dict[str, tuple[float, float]] = {v: (u.vx, u.vy) for v, u in ups.items()}
            estimates["ego"] = (e.vx, e.vy)
            for name, (ex, ey) in estimates.items():
                errs[name].append(math.hypot(ex - vx, ey - vy) / h)
            for name, u in ups.items():
                quality[name].append(u.quality)
    return out


def format_report(res: HeldOutResult, conditions: list[str]) -> str:
    """Markdown: median error (rad/s) per condition and estimate, per floor class for the
    three the pipeline can send."""
    by_class = SENT
    lines = ["| condition | " + " | ".join(ESTIMATES) + " | ego declined | "
             + " | ".join(f"{e} {k}" for e in by_class for k in FLOORS) + " |",
             "|---|" + "---:|" * (len(ESTIMATES) + 1 + len(by_class) * len(FLOORS))]
    for c in conditions:
        cells = [f"{res.median(c, e):.3f}" for e in ESTIMATES]
        cells.append(f"{res.declined(c, 'ego'):.0%}")
        cells += [f"{res.median(c, e, k):.3f}" for e in by_class for k in FLOORS]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["\n| condition | gated quality, median | p10 | learned quality, median | p10 |",
              "|---|---:|---:|---:|---:|"]
    for c in conditions:
        cells = []
        for est in ("gated", "learned"):
            q = res.sent([c], est)[1]
            cells += [f"{np.median(q):.0f}", f"{np.percentile(q, 10):.0f}"] if q.size else ["-"] * 2
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    held = [c for c in conditions if c != "nominal"] or conditions
    for est in by_class:
        hi, lo, n_hi, n_lo = res.by_quality(held, est)
        e, q = res.sent(held, est)
        rho = spearman(q, e) if e.size > 2 else math.nan
        lines.append(f"\nheld-out conditions pooled, {est}: error {hi:.3f} rad/s at quality >= "
                     f"200 ({n_hi} updates), {lo:.3f} at 1-99 ({n_lo} updates); Spearman of "
                     f"quality against error {rho:.2f}")
    return "\n".join(lines)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation (average ranks for ties)."""
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


FORWARD_CONDITIONS: dict[str, tuple[str, float, float | None, str]] = {
    "nominal": ("as trained (the collision test scenes)", 1.0, None, "nominal"),
    "miscalibrated": ("channel residuals 3x the training spread", 3.0, None, "nominal"),
    "sparse": ("obstacle and floor facets at 0.3x density (training 0.7-1.3x)", 1.0, 0.3,
               "nominal"),
    "varied": ("the spans of dataset make --physics wide (obstacle levels, partial occlusion, "
               "ceilings, multipath, leakage, antenna and receiver errors)", 1.0, None, "wide"),
}
DISTANCE_BANDS_M: tuple[tuple[float, float], ...] = ((0.0, 0.5), (0.5, 1.0), (1.0, 1.5),
                                                     (1.5, math.inf))


@dataclass
class ForwardResult:
    """Per condition: sector labels, decisions at p >= 0.5, materials and distances (m)."""

    labels: dict[str, np.ndarray] = field(default_factory=dict)
    decisions: dict[str, np.ndarray] = field(default_factory=dict)
    materials: dict[str, np.ndarray] = field(default_factory=dict)
    distances: dict[str, np.ndarray] = field(default_factory=dict)

    def rates(self, condition: str, mask: np.ndarray | None = None) -> tuple[float, float, float]:
        """(accuracy, specificity: free sectors called free, recall: obstacles found)."""
        y, d = self.labels[condition], self.decisions[condition]
        if mask is not None:
            y, d = y[mask], d[mask]
        free, hit = y == 0, y == 1
        return (float(np.mean(d == y)) if y.size else math.nan,
                float(np.mean(d[free] == 0)) if free.any() else math.nan,
                float(np.mean(d[hit] == 1)) if hit.any() else math.nan)


def forward_held_out(profile_name: str, conditions: list[str], jobs: int,
                     progress: bool = True, models: Path | None = None) -> ForwardResult:
    """The first ``jobs`` collision test scenes (seed 0) under each forward condition; the
    collision model from ``models`` (default the shipped one)."""
    from batmobility.cli.evaluate_level import collision_test_frames, sector_decisions
    from onboard_agent.dsp.capon import CaponProcessor
    from onboard_agent.inference import collision_model
    from onboard_agent.paths import collision_model_file
    from onboard_agent.radar.cube import CubeAssembler
    from onboard_agent.radar.profile import load_profile

    prof = load_profile(profile_name)
    model = collision_model(collision_model_file(models))
    out = ForwardResult()
    for cond in conditions:
        _, severity, density, physics = FORWARD_CONDITIONS[cond]
        asm, capon = CubeAssembler(prof.front), CaponProcessor(prof)
        frames = collision_test_frames(prof, jobs, severity, density, progress,
                                       f"forward {cond}", physics)
        out.decisions[cond] = np.concatenate(
            [sector_decisions(capon, model, asm.frame_bytes(raw, k))
             for k, (raw, _) in enumerate(frames)])
        out.labels[cond] = np.concatenate([np.asarray(t.labels, np.int64) for _, t in frames])
        out.materials[cond] = np.asarray([m for _, t in frames for m in (t.materials or ())])
        out.distances[cond] = np.concatenate(
            [np.asarray(t.distances, np.float64) for _, t in frames])
    return out


def format_forward(res: ForwardResult) -> str:
    """Markdown: accuracy / specificity / recall per condition, per material and distance."""
    conds = list(res.labels)
    head = "| " + " | ".join(["slice", *conds]) + " |"
    lines = ["forward sectors (accuracy / specificity / recall at p >= 0.5):", head,
             "|---|" + "---:|" * len(conds)]

    def row(name: str, masks: dict[str, np.ndarray | None]) -> str:
        cells = []
        for c in conds:
            m = masks[c]
            n = int(res.labels[c].size if m is None else m.sum())
            a, sp, rc = res.rates(c, m)
            cells.append(f"{a:.3f} / {sp:.2f} / {rc:.2f} ({n})")
        return f"| {name} | " + " | ".join(cells) + " |"

    lines.append(row("all", dict.fromkeys(conds)))
    for mat in sorted(set(np.concatenate(list(res.materials.values())).tolist())):
        lines.append(row(f"material {mat}", {c: res.materials[c] == mat for c in conds}))
    for lo, hi in DISTANCE_BANDS_M:
        name = f"distance {lo:g}-{hi:g} m" if math.isfinite(hi) else f"distance >= {lo:g} m"
        lines.append(row(name, {c: (res.distances[c] >= lo) & (res.distances[c] < hi)
                                for c in conds}))
    return "\n".join(lines)


def held_out_command(
    profile: Annotated[str, typer.Option("--profile", "-p", help="profile name")] = "40hz",
    condition: Annotated[list[str] | None, typer.Option(
        "--condition", "-c", help=f"condition(s) (repeatable; default all: "
        f"{', '.join(CONDITIONS)})")] = None,
    frames: Annotated[int, typer.Option(min=1, help="scored frames per run")] = 8,
    seeds: Annotated[int, typer.Option(min=1, help="scenes per run setting")] = 1,
    jobs: Annotated[int, typer.Option(min=0, help="forward test scenes per forward condition "
                                      "(4 frames each; 0 = no forward part)")] = 60,
    out: Annotated[Path | None, typer.Option(help="also write the medians as JSON")] = None,
    models: Annotated[Path | None, typer.Option(
        help="folder with flow_<profile>.onnx and collision.onnx to score instead of the "
             "shipped models")] = None,
) -> None:
    """Downward angular-flow error of the shipped (gated), learned and ego-motion estimates
    on physics never in the training data, against the nominal (trained) physics: held-out
    surfaces (asphalt, foam, polished floor) at 0.15 and 0.4 m/s, under each condition; then
    the collision decisions on the collision test scenes under the forward conditions
    (nominal, miscalibrated, sparse), per material and distance band."""
    from onboard_agent.errors import UserError
    from onboard_agent.runtime.pipeline import single_threaded_blas

    chosen = condition or list(CONDITIONS)
    unknown = [c for c in chosen if c not in CONDITIONS]
    if unknown:
        raise UserError(f"--condition {', '.join(unknown)}: unknown; known: "
                        f"{', '.join(CONDITIONS)}")
    single_threaded_blas()
    res = evaluate_held_out(profile, chosen, frames, seeds, models=models)
    for c in chosen:
        typer.echo(f"{c}: {CONDITIONS[c].description}")
    typer.echo(format_report(res, chosen))
    if jobs:
        forward = forward_held_out(profile, list(FORWARD_CONDITIONS), jobs, models=models)
        for c, (what, *_) in FORWARD_CONDITIONS.items():
            typer.echo(f"forward {c}: {what}")
        typer.echo(format_forward(forward))
    if out is not None:
        data = {c: {e: res.median(c, e) for e in ESTIMATES} for c in chosen}
        out.write_text(json.dumps(data, indent=1))


def register(app: typer.Typer) -> None:
    from batmobility.cli.train import evaluate_app

    evaluate_app.command("held-out")(held_out_command)
