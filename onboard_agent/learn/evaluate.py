"""Scoring flow and collision models on held-out data, and the markdown + PNG report.

Flow errors are in angular flow (rad/s, array frame): prediction ``v / h_radar`` (velocity
from the model or the physics baseline of :mod:`onboard_agent.dsp.flow_quality`, h = the DSP's
altitude clamped to >= 0.1 m, exactly what the agent sends) against the true ``flow``. Per
axis: mean absolute error, RMSE and median absolute error, overall, per surface class and
per surface. Samples whose DSP altitude is invalid are left out of the flow errors (the agent
sends quality 0 and no flow for them) and counted. Collision: accuracy at p >= 0.5 per
material and per sector.

Models run through :mod:`onboard_agent.inference` (the shipped ONNX files), never torch.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard_agent.dsp.flow_quality import HeatmapAxes, baseline_velocity
from onboard_agent.inference import CollisionModel, FlowModel
from onboard_agent.learn.data import SURFACE_CLASSES, CollisionSplit, FlowSplit

MIN_ALTITUDE_M = 0.1
DISTANCE_BANDS_M: tuple[tuple[float, float], ...] = (
    (0.0, 0.5), (0.5, 0.9), (0.9, 1.1), (1.1, 2.0), (2.0, 6.0), (6.0, math.inf))
"""Bands of the distance to the nearest obstacle (m) for the collision table; 0.9-1.1 m
straddles the 1 m label boundary, 6 m+ means nothing in the sector."""


def angular_flow(velocity: np.ndarray, altitude_m: np.ndarray) -> np.ndarray:
    """(n, 2) velocity m/s and (n,) altitude m -> (n, 2) angular flow rad/s."""
    return velocity / np.maximum(altitude_m, MIN_ALTITUDE_M)[:, None]


def flow_stats(err: np.ndarray) -> dict[str, float]:
    """Per-axis MAE / RMSE / median |error| of (n, 2) angular-flow errors (rad/s)."""
    a = np.abs(err)
    out: dict[str, float] = {"n": float(err.shape[0])}
    for i, axis in enumerate("xy"):
        out[f"mae_{axis}"] = float(a[:, i].mean()) if a.size else float("nan")
        out[f"rmse_{axis}"] = float(np.sqrt((err[:, i] ** 2).mean())) if a.size else float("nan")
        out[f"median_{axis}"] = float(np.median(a[:, i])) if a.size else float("nan")
    return out


@dataclass
class FlowEvaluation:
    """Errors of one profile's model and of the physics baseline on one split."""

    profile: str
    model_err: np.ndarray  # (n, 2) rad/s
    baseline_err: np.ndarray  # (n, 2) rad/s
    split: FlowSplit  # the samples with a valid DSP altitude
    invalid_altitude: int = 0  # samples left out
    latency_ms: dict[str, float] = field(default_factory=dict)

    def groups(self) -> dict[str, np.ndarray]:
        """Masks: 'all', each surface class present, each surface."""
        g: dict[str, np.ndarray] = {"all": np.ones(len(self.split), bool)}
        for c in SURFACE_CLASSES:
            m = self.split.surface_class == c
            if m.any():
                g[c] = m
        for s in sorted(set(self.split.surface.tolist())):
            g[f"surface:{s}"] = self.split.surface == s
        return g

    def table(self) -> dict[str, dict[str, dict[str, float]]]:
        """{group: {"model": stats, "baseline": stats}}."""
        return {
            name: {"model": flow_stats(self.model_err[m]),
                   "baseline": flow_stats(self.baseline_err[m])}
            for name, m in self.groups().items()
        }


def evaluate_flow(model: FlowModel, split: FlowSplit, batch: int = 256) -> FlowEvaluation:
    """Run ``model`` and the physics baseline over ``split``; also time single-sample runs."""
    if split.heatmap_shape != model.input_shape:
        raise ValueError(f"split heatmaps {split.heatmap_shape} vs model {model.input_shape}")
    invalid = int((~split.altitude_valid).sum())
    split = split.subset(split.altitude_valid)
    pred = np.concatenate(
        [model.predict(split.heatmaps[i : i + batch]) for i in range(0, len(split), batch)]
    ) if len(split) else np.zeros((0, 2), np.float32)
    axes = HeatmapAxes.from_profile(model.profile)
    base = baseline_velocity(split.heatmaps, axes).velocity if len(split) else pred
    h = split.altitude_radar
    ev = FlowEvaluation(
        profile=model.profile.name,
        model_err=angular_flow(pred, h) - split.flow,
        baseline_err=angular_flow(base, h) - split.flow,
        split=split,
        invalid_altitude=invalid,
    )
    if len(split):
        ev.latency_ms = single_latency_ms(lambda x: model.predict(x), split.heatmaps[0])
    return ev


def single_latency_ms(fn: Any, sample: np.ndarray, runs: int = 200) -> dict[str, float]:
    """p50 / p99 wall time (ms) of ``fn(sample)`` after a short warm-up."""
    for _ in range(10):
        fn(sample)
    t = np.empty(runs)
    for i in range(runs):
        t0 = time.perf_counter()
        fn(sample)
        t[i] = time.perf_counter() - t0
    return {"p50": float(np.percentile(t, 50) * 1e3), "p99": float(np.percentile(t, 99) * 1e3)}


@dataclass
class CollisionEvaluation:
    """Per-sample correctness of the collision model on one split."""

    correct: np.ndarray  # (n,) bool
    split: CollisionSplit

    def table(self) -> dict[str, dict[str, float]]:
        """{group: {"n", "accuracy"}} for all, each material, each sector and each band of
        :data:`DISTANCE_BANDS_M` (distance to the nearest obstacle in the sector, where the
        dataset records it)."""
        groups = {"all": np.ones(len(self.split), bool)}
        for m in sorted(set(self.split.material.tolist())):
            groups[f"material:{m}"] = self.split.material == m
        for s in sorted(set(self.split.sector.tolist())):
            groups[f"sector:{s}"] = self.split.sector == s
        d = self.split.distance
        for lo, hi in DISTANCE_BANDS_M:
            groups[f"distance:{lo:g}-{hi:g} m"] = (d >= lo) & ((d < hi) | math.isinf(hi))
        return {k: {"n": float(v.sum()), "accuracy": float(self.correct[v].mean())}
                for k, v in groups.items() if v.any()}


def collision_probabilities(model: CollisionModel, crops: np.ndarray, batch: int = 256
                            ) -> np.ndarray:
    """p(obstacle within range) (N,) of (N, 1, R, A) crops, run ``batch`` at a time."""
    if len(crops) == 0:
        return np.zeros(0, np.float32)
    return np.concatenate([model.probabilities(crops[i : i + batch])
                           for i in range(0, len(crops), batch)])


def evaluate_collision(
    model: CollisionModel, split: CollisionSplit, threshold: float = 0.5, batch: int = 256
) -> CollisionEvaluation:
    """Obstacle decision p >= threshold against the labels."""
    p = collision_probabilities(model, split.crops, batch)
    return CollisionEvaluation(correct=(p >= threshold).astype(np.int64) == split.label,
                               split=split)


# ---- report ---------------------------------------------------------------------------------
PAPER_MEDIAN_RAD_S = {"15hz": 0.091, "30hz": 0.093, "40hz": 0.097}
PAPER_PMW3901_MEDIAN_RAD_S = 0.230


def flow_table_md(ev: FlowEvaluation) -> list[str]:
    """Markdown table of the model vs the baseline per group (rad/s)."""
    lines = ["| group | n | model median x / y | model MAE x / y | model RMSE x / y "
             "| baseline median x / y | model median beats baseline |",
             "|---|---|---|---|---|---|---|"]
    for name, row in ev.table().items():
        m, b = row["model"], row["baseline"]
        better = [m[f"median_{a}"] < b[f"median_{a}"] for a in "xy"]
        beats = {(True, True): "yes", (True, False): "x only", (False, True): "y only",
                 (False, False): "NO"}[(better[0], better[1])]
        lines.append(
            f"| {name} | {int(m['n'])} | {m['median_x']:.3f} / {m['median_y']:.3f} "
            f"| {m['mae_x']:.3f} / {m['mae_y']:.3f} | {m['rmse_x']:.3f} / {m['rmse_y']:.3f} "
            f"| {b['median_x']:.3f} / {b['median_y']:.3f} | {beats} |"
        )
    return lines


def collision_table_md(ev: CollisionEvaluation) -> list[str]:
    """Markdown table of the accuracy per group."""
    return ["| group | n | accuracy |", "|---|---|---|",
            *(f"| {k} | {int(v['n'])} | {v['accuracy']:.3f} |" for k, v in ev.table().items())]


def _flow_md(ev: FlowEvaluation) -> list[str]:
    lines = [f"### Flow {ev.profile}", "", *flow_table_md(ev)]
    paper = PAPER_MEDIAN_RAD_S.get(ev.profile)
    lines += ["", f"{ev.invalid_altitude} samples with an invalid DSP altitude left out."]
    if paper is not None:
        lines.append(f"Paper (real flights): median flow error {paper} rad/s; PMW3901 optical "
                     f"flow {PAPER_PMW3901_MEDIAN_RAD_S} rad/s.")
    if ev.latency_ms:
        lines.append(f"Latency (one heatmap, onnxruntime): p50 {ev.latency_ms['p50']:.3f} ms, "
                     f"p99 {ev.latency_ms['p99']:.3f} ms.")
    return [*lines, f"![flow {ev.profile}](flow_{ev.profile}.png)", ""]


def _flow_png(ev: FlowEvaluation, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(13, 3.6))
    for err, label in ((ev.model_err, "model"), (ev.baseline_err, "baseline")):
        a = np.sort(np.abs(err).ravel())
        axs[0].plot(a, np.linspace(0, 1, a.size), label=label)
    axs[0].set_xlabel("|angular flow error| (rad/s)")
    axs[0].set_ylabel("CDF")
    axs[0].set_xlim(0, 0.5)
    speed = np.linalg.norm(ev.split.velocity, axis=1)
    mag = np.abs(ev.model_err).mean(axis=1)
    axs[1].scatter(speed, mag, s=3, alpha=0.4)
    axs[1].set_xlabel("speed (m/s)")
    axs[1].set_ylabel("model |error| (rad/s)")
    axs[2].scatter(ev.split.altitude, mag, s=3, alpha=0.4)
    axs[2].set_xlabel("altitude (m)")
    for ax in axs:
        ax.grid(True, alpha=0.3)
    axs[0].legend()
    fig.suptitle(f"flow {ev.profile}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(
    out_dir: Path, flows: list[FlowEvaluation], collision: CollisionEvaluation | None
) -> Path:
    """Write ``out_dir/report.md`` with one PNG per flow profile; returns the markdown path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = ["# BatMobility evaluation", "",
             "Angular flow errors in rad/s (array frame), held-out test split; the baseline is "
             "the non-learned v*sin(theta) ridge fit.", ""]
    for ev in flows:
        lines += _flow_md(ev)
        _flow_png(ev, out_dir / f"flow_{ev.profile}.png")
    if collision is not None:
        lines += ["### Collision", "", *collision_table_md(collision)]
        lines += ["", "Paper (real flights): 77-95 % per material.", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
