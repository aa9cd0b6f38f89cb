"""``batmobility bench dsp``: runs pinned in a child process and reports every stage."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from onboard_agent.dsp import CAPON_STAGES, FLOW_STAGES
from onboard_agent.dsp.ego_motion import EGO_STAGES


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "batmobility", "bench", "dsp", *args],
        capture_output=True, text=True, timeout=240, check=False,
    )


def test_bench_dsp_json_reports_stages_reference_and_ratio() -> None:
    proc = run_cli("-p", "50hz", "--updates", "60", "--ref-updates", "10", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["core"] in os.sched_getaffinity(0)
    prof = result["profiles"]["50hz"]
    assert set(prof["down"]["stages"]) == set(FLOW_STAGES)
    assert set(prof["front"]["stages"]) == set(CAPON_STAGES)
    for path in ("down", "front"):
        p50, p99 = prof[path]["total"]
        assert 0 < p50 <= p99
        assert prof[path]["ratio_p50"] == prof[path]["reference"][0] / p50
    ego = prof["ego_motion"]
    assert set(ego["stages"]) == set(EGO_STAGES)
    assert 0 < ego["total"][0] <= ego["total"][1] and 0 < ego["dsp"][0] <= ego["dsp"][1]
    assert ego["ratio_p50"] == ego["total"][0] / ego["dsp"][0]
    assert ego["valid_fraction"] == 1.0 and ego["mean_cells"] > 30


def test_bench_dsp_table_and_errors() -> None:
    proc = run_cli("-p", "40hz", "--updates", "50", "--ref-updates", "10")
    assert proc.returncode == 0, proc.stderr
    assert "downward update" in proc.stdout and "speed-up vs reference" in proc.stdout
    assert "40hz front: p99" in proc.stdout
    assert "ego-motion / DSP" in proc.stdout and "40hz ego-motion: p99" in proc.stdout
    bad = run_cli("-p", "nope")
    assert bad.returncode == 2 and "unknown profile 'nope'" in bad.stderr
    core = run_cli("-p", "40hz", "--core", "999")
    assert core.returncode == 2 and "--core 999" in core.stderr
