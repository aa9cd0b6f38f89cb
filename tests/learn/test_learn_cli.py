"""The `batmobility train`, `evaluate` and `bench models` commands, run as a user would."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

MAIN = "from batmobility.cli import main; main()"


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", MAIN, *args], capture_output=True, text=True,
                          timeout=240)


def test_dry_run_prints_params_and_flops() -> None:
    pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")
    out = _cli("train", "--dry-run")
    assert out.returncode == 0, out.stderr
    assert "flow_50hz" in out.stdout and "nano" in out.stdout and "80,514" in out.stdout
    assert "collision" in out.stdout and "MFLOPs" in out.stdout


def test_user_errors_are_one_line(tmp_path: Path) -> None:
    out = _cli("train", "--profile", "99hz", "--data", str(tmp_path))
    assert out.returncode == 2
    assert out.stderr.startswith("error: unknown profile '99hz'")
    assert "Traceback" not in out.stderr
    out = _cli("train", "--profile", "40hz", "--data", str(tmp_path))
    assert out.returncode == 2 and "no flow dataset for profile 40hz" in out.stderr
    out = _cli("train", "--profile", "40hz", "--mirror", "--data", str(tmp_path))
    assert out.returncode == 2 and out.stderr.startswith("error: --mirror: collision only")


@pytest.mark.slow
def test_train_ship_evaluate_bench(data_root: Path, tmp_path: Path) -> None:
    pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")
    models = tmp_path / "models"
    out = _cli("train", "--profile", "50hz", "--collision", "--data", str(data_root),
               "--runs", str(tmp_path / "runs"), "--epochs", "3", "--lr", "1e-3",
               "--ship", "--models", str(models))
    assert out.returncode == 0, out.stderr
    for f in ("flow_50hz.onnx", "flow_50hz.md", "collision.onnx", "collision.md"):
        assert (models / f).exists(), f
    card = (models / "flow_50hz.md").read_text()
    assert "generator seed 11" in card and "## Test (held-out surfaces)" in card
    assert "| smooth |" in card  # the per-class test table
    assert "batmobility dataset make --profile 50hz" in card and "--flow-train 384" in card
    ccard = (models / "collision.md").read_text()
    assert "material:glass" in ccard
    # the reproduce lines regenerate the data and repeat the run's options
    assert "--kind collision --seed 11 --collision-frames 117 --collision-test-frames 32" in ccard
    assert "--collision --collision-data 40hz --no-augment" in ccard
    out = _cli("evaluate", "--report", str(tmp_path / "rep"), "--data", str(data_root),
               "--models", str(models), "--profile", "50hz")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "rep" / "report.md").exists()
    out = _cli("bench", "models", "--profile", "50hz", "--models", str(models), "--runs", "50")
    assert out.returncode == 0, out.stderr
    assert "flow_50hz" in out.stdout and "trained" in out.stdout and "speed-up" in out.stdout
