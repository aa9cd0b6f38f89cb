"""``batmobility evaluate level``: do the flow and collision estimates depend on the absolute
signal level?

A real board's level differs with its RX gain, antenna, unit, floor and height by tens of dB.
This replays the same simulated frames with every raw I/Q code scaled by each gain of
``--gains`` (dB; rounded and saturated to the ADC's range by
:func:`onboard_agent.radar.raw.scale_frame`, so clipping and quantisation are real) through the
flight pipelines:

* downward: the shipped velocity (``gated``) and the learned model alone (``learned``), level
  runs at a constant velocity over one floor of each class (ClosedLoopRadars, fixed floor
  density); the error is ``|v_est - v_true| / h`` (rad/s) per frame after the FIFO is full;
* forward: the test split's collision scenes (``collision_sim``, seed 0), decisions at
  p >= 0.5 per sector against the labels.

Per gain: the median flow error and its change against 0 dB, the collision accuracy and the
share of sector decisions that differ from 0 dB. ``--level fixed`` runs the paper's fixed
ln-power windows instead of the noise-floor reference (dsp/level.py), for comparison.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
import typer

from onboard_agent.radar.profile import Profile

if TYPE_CHECKING:
    from onboard_agent.dsp.capon import CaponProcessor
    from onboard_agent.inference import CollisionModel
    from onboard_agent.radar.cube import RadarFrame
    from onboard_agent.sim.radar.simulator import FrameTruth

GAINS_DB: tuple[float, ...] = (-20.0, -14.0, -6.0, 0.0, 6.0, 10.0)
GAINS_TEXT = ",".join(f"{g:g}" for g in GAINS_DB)
FLOORS: dict[str, tuple[str, ...]] = {
    "rough": ("carpet", "asphalt"),
    "moderate": ("tile", "wood"),
    "smooth": ("polished_floor", "metal"),
}
HEIGHTS_M = (0.5, 1.0, 2.0)
SPEEDS_M_S = (0.15, 0.4)
DIRECTIONS_DEG = (0.0, 135.0)
VELOCITY_SOURCES: tuple[Literal["gated", "learned"], ...] = ("gated", "learned")


@dataclass(frozen=True)
class FlowCase:
    """One downward run: level flight at ``velocity_m_s`` (array frame) ``height_m`` above
    ``floor``."""

    floor: str
    height_m: float
    velocity_m_s: tuple[float, float]
    seed: int


def flow_cases(floors: dict[str, tuple[str, ...]] = FLOORS, heights: tuple[float, ...] = HEIGHTS_M,
               speeds: tuple[float, ...] = SPEEDS_M_S,
               directions: tuple[float, ...] = DIRECTIONS_DEG) -> list[FlowCase]:
    """Every (floor, height, speed, direction), each with its own scene seed."""
    out: list[FlowCase] = []
    for names in floors.values():
        for floor in names:
            for h in heights:
                for s in speeds:
                    for d in directions:
                        a = math.radians(d)
                        out.append(FlowCase(floor, h, (s * math.cos(a), s * math.sin(a)),
                                            len(out)))
    return out


def with_level(profile: Profile, level: Literal["noise", "fixed"]) -> Profile:
    """``profile`` with both radars' level reference set to ``level``."""
    return profile.model_copy(update={
        "flow": profile.flow.model_copy(update={"level": level}),
        "obstacle": profile.obstacle.model_copy(update={"level": level}),
    })


@dataclass
class FlowLevelResult:
    """Per gain (dB) and velocity source: the per-frame angular-flow errors (rad/s), and the
    floor class of each."""

    errors: dict[float, dict[str, list[float]]] = field(default_factory=dict)
    klass: list[str] = field(default_factory=list)

    def median(self, gain_db: float, source: str, klass: str | None = None) -> float:
        e = np.asarray(self.errors[gain_db][source])
        if klass is not None:
            e = e[np.asarray(self.klass) == klass]
        return float(np.median(e)) if e.size else math.nan


def flow_level(profile: Profile, cases: list[FlowCase], gains_db: tuple[float, ...],
               frames: int = 10, progress: bool = True, models: Path | None = None
               ) -> FlowLevelResult:
    """Run every case's frames at every gain through both velocity sources; the flow model
    from ``models`` (a folder with ``flow_<profile>.onnx``; default the shipped one)."""
    from tqdm import tqdm

    from onboard_agent.inference import flow_model
    from onboard_agent.radar.cube import CubeAssembler
    from onboard_agent.radar.raw import scale_frame
    from onboard_agent.runtime.pipeline import DownwardPipeline
    from onboard_agent.sim.px4.vehicle import TrueState
    from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars
    from onboard_agent.sim.radar.materials import SURFACES

    profiles = {s: profile.with_velocity(s) for s in VELOCITY_SOURCES}
    model = flow_model(profile, profile.model_file(models))
    period = profile.down.frame_period_ms / 1000
    skip = math.ceil(profile.fifo_loops / profile.down.loops_per_frame)
    out = FlowLevelResult({g: {s: [] for s in VELOCITY_SOURCES} for g in gains_db})
    for case in tqdm(cases, desc="downward runs", unit="run", disable=not progress):
        world = ClosedLoopRadars(profile, case.floor, "open", seed=case.seed, budget_ms=0.0)
        vx, vy = case.velocity_m_s
        raws = []
        for k in range(frames + skip):
            t = k * period
            state = TrueState(t, (vx * t, vy * t, -case.height_m), (vx, vy, 0.0),
                              0.0, 0.0, 0.0, 0.0, True)
            raws.append(world.step(state)[0])
        out.klass += [SURFACES[case.floor].klass] * frames
        for g in gains_db:
            for source, prof in profiles.items():
                pipe, asm = DownwardPipeline(prof, model), CubeAssembler(prof.down)
                errs = out.errors[g][source]
                for k, raw in enumerate(raws):
                    u = pipe.process(asm.frame_bytes(scale_frame(raw, prof.down, g), k))
                    if k < skip:
                        continue
                    err = math.hypot(u.vx - vx, u.vy - vy) / case.height_m
                    errs.append(err if math.isfinite(err) else math.inf)
    return out


@dataclass
class CollisionLevelResult:
    """Sector labels (frames, 3) and, per gain (dB), the decisions at p >= 0.5 (-1: the map
    was invalid)."""

    labels: np.ndarray
    decisions: dict[float, np.ndarray]

    def accuracy(self, gain_db: float) -> float:
        return float(np.mean(self.decisions[gain_db] == self.labels))

    def changed(self, gain_db: float, reference_db: float = 0.0) -> float:
        """Share of sector decisions that differ from those at ``reference_db``."""
        return float(np.mean(self.decisions[gain_db] != self.decisions[reference_db]))

    def frames_changed(self, gain_db: float, reference_db: float = 0.0) -> float:
        """Share of frames with any sector decision unlike at ``reference_db``."""
        differ = self.decisions[gain_db] != self.decisions[reference_db]
        return float(np.mean(differ.any(axis=1)))


def collision_test_frames(profile: Profile, jobs: int, severity: float = 1.0,
                          density: float | None = None, progress: bool = True,
                          desc: str = "forward scenes", physics: str = "nominal"
                          ) -> list[tuple[bytes, FrameTruth]]:
    """Raw frames and truth of the first ``jobs`` collision test scenes (seed 0;
    ``collision_sim``'s ``severity``, ``density`` and ``physics`` for held-out physics)."""
    from tqdm import tqdm

    from onboard_agent.sim.datasets.dataset import FRAMES_PER_COLLISION_JOB, collision_sim

    out = []
    for j in tqdm(range(jobs), desc=desc, unit="scene", disable=not progress):
        sim = collision_sim(profile, 0, "test", j, severity, density, physics)
        for k in range(FRAMES_PER_COLLISION_JOB):
            truth = sim.truth(k)
            assert truth.labels is not None
            out.append((sim.raw(k), truth))
    return out


def sector_decisions(capon: CaponProcessor, model: CollisionModel, frame: RadarFrame
                     ) -> np.ndarray:
    """Collision decisions (p >= 0.5) per sector of one forward frame, int64 (3,); -1 when
    the map is invalid (wrong against any label)."""
    res = capon.update_frame(frame)
    if not res.valid:
        return np.full(3, -1, dtype=np.int64)
    return (model.probabilities(capon.model_input(res)) >= 0.5).astype(np.int64)


def collision_level(profile: Profile, jobs: int, gains_db: tuple[float, ...],
                    progress: bool = True, models: Path | None = None) -> CollisionLevelResult:
    """The first ``jobs`` collision test scenes (seed 0) at every gain; the collision model
    from ``models`` (a folder with ``collision.onnx``; default the shipped one)."""
    from onboard_agent.dsp.capon import CaponProcessor
    from onboard_agent.inference import collision_model
    from onboard_agent.paths import collision_model_file
    from onboard_agent.radar.cube import CubeAssembler
    from onboard_agent.radar.raw import scale_frame

    model = collision_model(collision_model_file(models))
    asm, capon = CubeAssembler(profile.front), CaponProcessor(profile)
    frames = collision_test_frames(profile, jobs, progress=progress)
    labels = np.asarray([t.labels for _, t in frames], dtype=np.int64)
    decisions = {g: np.asarray([sector_decisions(capon, model, asm.frame_bytes(
        scale_frame(raw, profile.front, g), k)) for k, (raw, _) in enumerate(frames)])
        for g in gains_db}
    return CollisionLevelResult(labels, decisions)


def format_report(flow: FlowLevelResult, collision: CollisionLevelResult,
                  gains_db: tuple[float, ...]) -> str:
    """Markdown tables: flow medians (rad/s) and change against 0 dB; collision accuracy and
    decisions changed."""
    lines = ["| gain dB | gated rad/s | change | rough | moderate | smooth | learned rad/s "
             "| change | collision acc | decisions changed | frames changed |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for g in gains_db:
        gated, learned = flow.median(g, "gated"), flow.median(g, "learned")
        gated0, learned0 = flow.median(0.0, "gated"), flow.median(0.0, "learned")
        by_class = " | ".join(f"{flow.median(g, 'gated', k):.3f}" for k in FLOORS)
        lines.append(
            f"| {g:+g} | {gated:.3f} | {gated / gated0 - 1:+.1%} | {by_class} | {learned:.3f} | "
            f"{learned / learned0 - 1:+.1%} | {collision.accuracy(g):.3f} | "
            f"{collision.changed(g):.1%} | {collision.frames_changed(g):.1%} |")
    return "\n".join(lines)


def level_command(
    profile: Annotated[str, typer.Option("--profile", "-p", help="profile name")] = "40hz",
    gains: Annotated[str, typer.Option(help="comma-separated gains, dB (0 is added)")] =
        GAINS_TEXT,
    frames: Annotated[int, typer.Option(min=1, help="scored frames per downward run")] = 8,
    jobs: Annotated[int, typer.Option(min=1, help="forward test scenes (4 frames each)")] = 60,
    level: Annotated[str, typer.Option(help="'noise' (shipped) or 'fixed' (the paper's "
                                       "fixed windows)")] = "noise",
    out: Annotated[Path | None, typer.Option(help="also write the figures as JSON")] = None,
    models: Annotated[Path | None, typer.Option(
        help="folder with flow_<profile>.onnx and collision.onnx to score instead of the "
             "shipped models")] = None,
) -> None:
    """Replay simulated frames with the raw samples scaled by each gain (-20..+10 dB by
    default, saturated at the ADC's range) and report how much the downward angular-flow
    error (median over rough / moderate / smooth floors at 0.5, 1 and 2 m, 0.15 and 0.4 m/s)
    and the collision decisions (test scenes) move against 0 dB."""
    from onboard_agent.errors import UserError
    from onboard_agent.radar.profile import load_profile
    from onboard_agent.runtime.pipeline import single_threaded_blas

    if level not in ("noise", "fixed"):
        raise UserError(f"--level {level!r}: use 'noise' or 'fixed'")
    try:
        gain_list = sorted({0.0, *(float(g) for g in gains.split(",") if g.strip())})
    except ValueError as exc:
        raise UserError(f"--gains {gains!r}: not a list of numbers ({exc})") from None
    if not all(math.isfinite(g) and -40.0 <= g <= 40.0 for g in gain_list):
        raise UserError(f"--gains {gains!r}: each gain must lie within -40..+40 dB")
    single_threaded_blas()
    prof = with_level(load_profile(profile), "noise" if level == "noise" else "fixed")
    chosen = tuple(gain_list)
    flow = flow_level(prof, flow_cases(), chosen, frames, models=models)
    collision = collision_level(prof, jobs, chosen, models=models)
    typer.echo(format_report(flow, collision, chosen))
    if out is not None:
        data = {f"{x:g}": {"gated": flow.median(x, "gated"), "learned": flow.median(x, "learned"),
                           **{f"gated_{k}": flow.median(x, "gated", k) for k in FLOORS},
                           "collision_accuracy": collision.accuracy(x),
                           "collision_changed": collision.changed(x),
                           "collision_frames_changed": collision.frames_changed(x)}
                for x in chosen}
        out.write_text(json.dumps(data, indent=1))


def register(app: typer.Typer) -> None:
    from batmobility.cli.train import evaluate_app

    evaluate_app.command("level")(level_command)
