"""The fixed-vs-auto evaluation's bookkeeping (batmobility.evaluate_profiles): the bar check
catches each way auto can miss it, and the report holds the table, the switches and the PNG.
The flights themselves are ``batmobility evaluate flight --segment-seeds N`` (lockstep
unless ``auto`` is compared or ``--realtime`` is given)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from batmobility.evaluate_flight import FlightEvaluation, write_report
from batmobility.evaluate_profiles import (
    SEGMENT_KINDS,
    SegmentRun,
    SegmentStats,
    bar_check,
    segment_mission,
    segment_table,
)
from onboard_agent.errors import ConfigError
from onboard_agent.flight.mission import mission_from_dict


def run(profile: str, errors: tuple[float, float, float], mission: float,
        switches: tuple[float, ...] = (), collisions: int = 0, seed: int = 0) -> SegmentRun:
    r = SegmentRun(profile, "carpet", seed, "finished", collisions, 0.8, mission,
                   switch_times_s=list(switches),
                   switches=[f"auto a -> b: reason {i}" for i in range(len(switches))],
                   min_switch_gap_s=min((b - a for a, b in itertools.pairwise(switches)),
                                        default=math.inf),
                   timeline=[(0.0, 40.0, 0.0, 0.01), (1.0, 30.0, 0.4, 0.02)])
    r.segments = [SegmentStats(k, e, 2 * e, 100, 0.05, 0.4, 1, 0.02 if k == "hover"
                               else math.nan) for k, e in zip(SEGMENT_KINDS, errors, strict=True)]
    return r


FIXED = [run("30hz", (0.040, 0.030, 0.300), 0.080), run("40hz", (0.050, 0.040, 0.200), 0.070)]


def test_the_bar_passes_only_when_auto_earns_it():
    good = run("auto", (0.042, 0.031, 0.210), 0.060, switches=(10.0, 20.0))
    lines = bar_check(segment_table([*FIXED, good]))
    assert all(line.startswith("PASS") for line in lines), lines
    assert len(lines) == 3 + 3  # three segments, whole mission, switch rate, collisions
    # 11 % worse than the best fixed profile on one segment
    bad = run("auto", (0.0446, 0.031, 0.210), 0.060, switches=(10.0, 20.0))
    fails = [x for x in bar_check(segment_table([*FIXED, bad])) if x.startswith("FAIL")]
    assert fails == ["FAIL carpet hover: auto 0.045 m/s vs best fixed 30hz 0.040 m/s "
                     "(limit +10 %)"]
    # not better than every fixed profile on the whole mission
    tie = run("auto", (0.042, 0.031, 0.210), 0.070)
    fails = [x for x in bar_check(segment_table([*FIXED, tie])) if x.startswith("FAIL")]
    assert len(fails) == 1 and "not beaten: 40hz" in fails[0]
    # switches 4 s apart, a collision
    fast = run("auto", (0.042, 0.031, 0.210), 0.060, switches=(10.0, 14.0), collisions=1)
    fails = [x for x in bar_check(segment_table([*FIXED, fast])) if x.startswith("FAIL")]
    assert [f.split(":")[0] for f in fails] == ["FAIL carpet switch rate",
                                                "FAIL carpet collisions with auto"]


def test_seed_means_and_the_report(tmp_path: Path):
    runs = [*FIXED, run("30hz", (0.060, 0.050, 0.400), 0.100, seed=1),
            run("auto", (0.042, 0.031, 0.210), 0.060, switches=(10.0, 20.0))]
    table = segment_table(runs)
    assert math.isclose(table["carpet"]["hover"]["30hz"]["flow_error_m_s"], 0.050)
    assert table["carpet"]["mission"]["30hz"]["runs"] == 2
    ev = FlightEvaluation(segments=runs)
    report = write_report(ev, tmp_path).read_text()
    assert "## Fixed profiles vs auto" in report and "| hover | auto | 0.042 |" in report
    assert "auto a -> b: reason 1" in report
    assert (tmp_path / "auto_timeline_carpet.png").stat().st_size > 10_000


def test_the_mission_is_flyable_by_the_fast_profiles_only():
    mission, kinds = segment_mission()
    assert set(kinds) == {"", *SEGMENT_KINDS}
    mission_from_dict(mission, "segments", 1.84)  # 40 / 50 Hz v_max
    with pytest.raises(ConfigError, match=r"exceeds the limit 1\.62 m/s"):
        mission_from_dict(mission, "segments", 1.62)  # 15 / 30 Hz v_max
