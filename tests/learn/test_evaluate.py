"""Evaluation metrics (hand-checked), grouped tables and the markdown + PNG report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard_agent.inference import collision_model, flow_model
from onboard_agent.learn.data import load_collision_split, load_flow_split
from onboard_agent.learn.evaluate import (
    angular_flow,
    evaluate_collision,
    evaluate_flow,
    flow_stats,
    write_report,
)


def test_flow_stats_by_hand() -> None:
    err = np.array([[0.1, -0.2], [-0.3, 0.0], [0.2, 0.4]])
    s = flow_stats(err)
    assert s["n"] == 3
    assert s["mae_x"] == pytest.approx(0.2)
    assert s["rmse_x"] == pytest.approx(np.sqrt((0.01 + 0.09 + 0.04) / 3))
    assert s["median_x"] == pytest.approx(0.2)
    assert s["median_y"] == pytest.approx(0.2)
    assert s["mae_y"] == pytest.approx(0.2)


def test_angular_flow_clamps_altitude() -> None:
    out = angular_flow(np.array([[1.0, -0.5], [1.0, 1.0]]), np.array([2.0, 0.01]))
    np.testing.assert_allclose(out, [[0.5, -0.25], [10.0, 10.0]])


def test_evaluation_tables_and_report(flow_run, collision_run, data_root: Path, profile,
                                      tmp_path: Path) -> None:
    split = load_flow_split(data_root, "50hz", "test")
    ev = evaluate_flow(flow_model(profile, flow_run.onnx_path), split)
    table = ev.table()
    assert set(table) >= {"all", "rough", "moderate", "smooth", "surface:whiteboard"}
    assert table["all"]["model"]["n"] == len(split)
    assert sum(table[c]["model"]["n"] for c in ("rough", "moderate", "smooth")) == len(split)
    # The trained model's errors agree with a direct recomputation.
    pred = flow_model(profile, flow_run.onnx_path).predict(split.heatmaps)
    direct = np.abs(angular_flow(pred, split.altitude_radar) - split.flow)
    assert table["all"]["model"]["mae_x"] == pytest.approx(direct[:, 0].mean(), rel=1e-5)
    assert ev.latency_ms["p99"] >= ev.latency_ms["p50"] > 0

    cs = load_collision_split(data_root, "40hz", "test")
    cev = evaluate_collision(collision_model(collision_run.onnx_path), cs)
    ct = cev.table()
    assert {"all", "material:glass", "material:metal", "material:wall"} <= set(ct)
    assert ct["all"]["accuracy"] == pytest.approx(cev.correct.mean())
    bands = [k for k in ct if k.startswith("distance:")]
    assert "distance:6-inf m" in bands and "distance:0.9-1.1 m" in bands
    assert sum(ct[k]["n"] for k in bands) == len(cs)
    near = cs.distance < 0.5
    assert ct["distance:0-0.5 m"]["accuracy"] == pytest.approx(cev.correct[near].mean())

    md = write_report(tmp_path / "report", [ev], cev)
    text = md.read_text()
    assert "### Flow 50hz" in text and "| smooth |" in text and "material:glass" in text
    assert (tmp_path / "report" / "flow_50hz.png").stat().st_size > 1000


def test_invalid_radar_altitude_is_left_out(flow_run, data_root: Path, profile) -> None:
    split = load_flow_split(data_root, "50hz", "test")
    alt = split.altitude_radar.copy()
    alt[:10] = -1.0
    broken = type(split)(**{**split.__dict__, "altitude_radar": alt})
    ev = evaluate_flow(flow_model(profile, flow_run.onnx_path), broken)
    assert ev.invalid_altitude == 10
    assert ev.table()["all"]["model"]["n"] == len(split) - 10
    assert np.all(np.isfinite(ev.model_err)) and np.abs(ev.model_err).max() < 10


def test_beats_baseline_is_judged_per_axis() -> None:
    from onboard_agent.learn.data import FlowSplit
    from onboard_agent.learn.evaluate import FlowEvaluation, flow_table_md

    n = 4
    split = FlowSplit(np.zeros((n, 2, 4, 4), np.float32), np.zeros((n, 2), np.float32),
                      np.ones(n, np.float32), np.ones(n, np.float32),
                      np.zeros((n, 2), np.float32), np.array(["wood"] * n),
                      np.array(["moderate"] * n))
    model = np.tile([0.01, 0.20], (n, 1))  # better on x, worse on y
    base = np.tile([0.10, 0.05], (n, 1))
    rows = flow_table_md(FlowEvaluation("40hz", model, base, split))
    assert rows[2].startswith("| all | 4 |") and rows[2].endswith("| x only |")
    rows = flow_table_md(FlowEvaluation("40hz", base * 0.5, base, split))
    assert rows[2].endswith("| yes |")
