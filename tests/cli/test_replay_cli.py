"""`batmobility sim` -> `replay` -> `evaluate replay`, as a user runs them (real CLI)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
from helpers import run_cli


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cap") / "down"
    res = run_cli("sim", "--profile", "40hz", "--radar", "down", "--scene", "carpet",
                  "--seconds", "1", "--motion", "steps", "--seed", "4", "--out", str(out),
                  timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def test_replay_writes_the_architecture_csv_and_scores_against_truth(capture: Path,
                                                                     tmp_path: Path) -> None:
    pred = tmp_path / "pred.csv"
    res = run_cli("replay", str(capture), "--out", str(pred), timeout=300)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(pred.open()))
    assert list(rows[0]) == ["frame", "t", "vx", "vy", "flow_x", "flow_y", "altitude",
                             "quality"]
    assert len(rows) == 40
    # FIFO of 111 loops = 3 frames of 37: the first two updates have no estimate
    assert [r["vx"] for r in rows[:2]] == ["nan", "nan"] and rows[1]["quality"] == "0"
    assert float(rows[-1]["t"]) == pytest.approx(39 * 0.025 + 37 * 660e-6, abs=1e-6)
    assert all(int(r["quality"]) > 0 for r in rows[2:])
    scored = run_cli("evaluate", "replay", str(pred), str(capture / "truth.csv"), timeout=300)
    assert scored.returncode == 0, scored.stderr
    values = dict(line.split() for line in scored.stdout.splitlines())
    assert float(values["scored"]) == 38
    # a wrong sign or axis would give errors of the order of the speeds (~0.5-1.5 rad/s)
    assert float(values["median_flow_x"]) < 0.25 and float(values["median_flow_y"]) < 0.25
    altitude = [float(r["altitude"]) for r in rows if r["altitude"] != "nan"]
    truth = list(csv.DictReader((capture / "truth.csv").open()))
    assert math.isclose(sum(altitude) / len(altitude),
                        sum(float(t["altitude"]) for t in truth) / len(truth), abs_tol=0.1)


def test_mismatching_profile_is_a_clear_error(capture: Path, tmp_path: Path) -> None:
    res = run_cli("replay", str(capture), "--out", str(tmp_path / "p.csv"), "--profile", "30hz",
                  timeout=300)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert "does not follow profile 30hz" in res.stderr and "loops_per_frame" in res.stderr
