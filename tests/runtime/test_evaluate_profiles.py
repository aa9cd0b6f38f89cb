"""The fixed-vs-auto evaluation's bookkeeping (batmobility.evaluate_profiles): the bar check
catches each way auto can miss it, and the report holds the table, the switches and the PNG.
The flights themselves are ``batmobility evaluate flight --segment-seeds N`` (lockstep
unless ``auto`` is compared or ``--realtime`` is given)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from batmobility.evaluate_flight import FlightEvaluation, write_report
from batmobility.evaluate_profiles import (
    METRICS,
    SEGMENT_KINDS,
    Capture,
    SegmentRun,
    SegmentStats,
    _Sample,
    _summarise,
    bar_check,
    capture_errors,
    segment_mission,
    segment_table,
)
from onboard_agent.errors import ConfigError
from onboard_agent.flight.flow import FlowMount
from onboard_agent.flight.mission import mission_from_dict


def run(profile: str, errors: tuple[float, float, float], mission: float,
        switches: tuple[float, ...] = (), collisions: int = 0, seed: int = 0) -> SegmentRun:
    r = SegmentRun(profile, "carpet", seed, "finished", collisions, 0.8, mission,
                   capture_error_m_s=mission / 2,
                   switch_times_s=list(switches),
                   switches=[f"auto a -> b: reason {i}" for i in range(len(switches))],
                   min_switch_gap_s=min((b - a for a, b in itertools.pairwise(switches)),
                                        default=math.inf),
                   timeline=[(0.0, 40.0, 0.0, 0.01), (1.0, 30.0, 0.4, 0.02)])
    r.segments = [SegmentStats(k, e, 2 * e, 100, 0.05, 0.4, 1, 0.02 if k == "hover"
                               else math.nan, capture_error_m_s=e / 2)
                  for k, e in zip(SEGMENT_KINDS, errors, strict=True)]
    return r


FIXED = [run("15hz", (0.030, 0.020, 0.100), 0.050),  # beyond its v_max in the fast cruise
         run("40hz", (0.040, 0.030, 0.300), 0.080), run("50hz", (0.050, 0.040, 0.200), 0.070)]


def test_the_bar_passes_only_when_auto_earns_it():
    good = run("auto", (0.031, 0.021, 0.210), 0.060, switches=(10.0, 20.0))
    lines = bar_check(segment_table([*FIXED, good]))
    assert all(line.startswith("PASS") for line in lines), lines
    assert len(lines) == 3 + 3  # three segments, whole mission, switch rate, collisions
    # the fast cruise and the whole mission against 40 / 50 Hz only: 15 Hz is named beside
    fast = next(x for x in lines if "fast cruise" in x)
    assert "best fixed 50hz 0.1000" in fast and "15hz 0.0500 beyond its v_max" in fast
    whole = next(x for x in lines if "whole mission" in x)
    assert "40hz 0.0400, 50hz 0.0350" in whole and "15hz 0.0250 beyond its v_max" in whole
    both = bar_check(segment_table([*FIXED, good]), metrics=tuple(METRICS))
    assert len(both) == 2 * 4 + 2 and sum("(now)" in x for x in both) == 4
    # 13 % worse than the best fixed profile on one segment
    bad = run("auto", (0.034, 0.021, 0.210), 0.060, switches=(10.0, 20.0))
    fails = [x for x in bar_check(segment_table([*FIXED, bad])) if x.startswith("FAIL")]
    assert fails == ["FAIL carpet hover (at capture): auto 0.0170 m/s vs best fixed 15hz "
                     "0.0150 m/s (limit +10 %)"]
    # not better than every fixed profile that can fly the mission
    tie = run("auto", (0.031, 0.021, 0.210), 0.070)
    fails = [x for x in bar_check(segment_table([*FIXED, tie])) if x.startswith("FAIL")]
    assert len(fails) == 1 and "not beaten: 50hz" in fails[0]
    # switches 4 s apart, a collision
    quick = run("auto", (0.031, 0.021, 0.210), 0.060, switches=(10.0, 14.0), collisions=1)
    fails = [x for x in bar_check(segment_table([*FIXED, quick])) if x.startswith("FAIL")]
    assert [f.split(":")[0] for f in fails] == ["FAIL carpet switch rate",
                                                "FAIL carpet collisions with auto"]


def test_seed_means_and_the_report(tmp_path: Path):
    runs = [*FIXED, run("15hz", (0.070, 0.050, 0.400), 0.100, seed=1),
            run("auto", (0.042, 0.031, 0.210), 0.060, switches=(10.0, 20.0))]
    table = segment_table(runs)
    assert math.isclose(table["carpet"]["hover"]["15hz"]["flow_error_m_s"], 0.050)
    assert table["carpet"]["mission"]["15hz"]["runs"] == 2
    ev = FlightEvaluation(segments=runs)
    report = write_report(ev, tmp_path).read_text()
    assert "## Fixed profiles vs auto" in report and "| hover | auto | 0.0210 | 0.042 |" in report
    assert "auto a -> b: reason 1" in report
    assert (tmp_path / "auto_timeline_carpet.png").stat().st_size > 10_000


def test_the_mission_is_flyable_by_the_fast_profiles_only():
    mission, kinds = segment_mission()
    assert set(kinds) == {"", *SEGMENT_KINDS}
    mission_from_dict(mission, "segments", 1.84)  # 40 / 50 Hz v_max
    with pytest.raises(ConfigError, match=r"exceeds the limit 1\.62 m/s"):
        mission_from_dict(mission, "segments", 1.62)  # 15 / 30 Hz v_max


def test_the_error_at_capture_is_against_the_velocity_of_the_updates_chirps():
    """An update's error is against the true velocity averaged over its window (vehicle time
    = clock + offset), not the velocity when it arrives: on a ramp of 1 m/s^2 an update
    that reads the window's mean exactly has no error, one that reads the final velocity
    is off by half the window's change."""
    t = np.arange(0.0, 2.0, 0.005)
    yaw = math.pi / 2  # facing east: north velocity is the body's -y
    truth = np.column_stack([t, t * 1.0, np.zeros_like(t), np.full_like(t, yaw)])
    mount = FlowMount()
    offset, end, window = 0.25, 1.0, 0.1  # the update's window ends at vehicle t 1.25 s
    inside = (t > end + offset - window) & (t <= end + offset)
    mean_vn = float(truth[inside, 1].mean())
    ax, ay = mount.body_to_array(0.0, -mean_vn)
    fx, fy = mount.body_to_array(0.0, -(end + offset))
    good = Capture(end, window, ax, ay, 1, 1 / 15)
    late = Capture(end, window, fx, fy, 1, 1 / 15)
    capture_errors([good, late], truth, mount, offset)
    assert good.error_m_s == pytest.approx(0.0, abs=1e-9)
    assert late.error_m_s == pytest.approx(end + offset - mean_vn, rel=1e-6)
    assert late.error_m_s == pytest.approx(window / 2, abs=0.003)
    assert good.t_vehicle == pytest.approx(end + offset)


def test_the_error_at_capture_is_a_mean_over_time_not_over_updates():
    """Three 50 Hz updates of error 0.03 and one 15 Hz update of error 0.01 in one segment:
    0.03 x 0.06 s + 0.01 x 0.067 s over 0.127 s, not the updates' mean of 0.025."""
    caps = [Capture(0.0, 0.02, 0.0, 0.0, 1, 1 / 50, error_m_s=0.03) for _ in range(3)]
    caps.append(Capture(0.0, 0.066, 0.0, 0.0, 1, 1 / 15, error_m_s=0.01))
    caps.append(Capture(0.0, 0.066, 0.0, 0.0, 1, 1 / 15))  # no truth: not counted
    run = _summarise("auto", "carpet", 0, "finished", {"collisions": 0.0,
                                                       "min_clearance_m": 1.0},
                     np.zeros((0, 4)), [_Sample(0.0, 1, "15hz", 15.0, 0.0, 0.01, 0)],
                     ["", "hover"], [], 0.0, caps)
    want = (0.03 * 3 / 50 + 0.01 / 15) / (3 / 50 + 1 / 15)
    assert run.capture_error_m_s == pytest.approx(want)
    seg = run.segment("hover")
    assert seg is not None and seg.capture_error_m_s == pytest.approx(want)


def test_a_leg_that_avoidance_held_back_counts_in_no_error():
    """Two fast legs: one flown at 1.75 m/s with error 0.05, one held back at 0.01 m/s (its
    gate closed) with the hover's error 0.003. The fast cruise's error is the flown leg's,
    not their mean of 0.027, and the whole mission weighs hover and fast cruise by their
    planned seconds, not by the samples left after the lost leg."""
    kinds = ["", "hover", "fast cruise", "hover", "fast cruise"]

    def samples(step: int, speed: float, err: float) -> list[_Sample]:
        return [_Sample(step + i / 20, step, "40hz", 40.0, speed, err, 0) for i in range(20)]

    flight = [*samples(1, 0.0, 0.004), *samples(2, 1.75, 0.05), *samples(3, 0.0, 0.004),
              *samples(4, 0.01, 0.003)]
    caps = [Capture(0.0, 0.025, 0.0, 0.0, st, 1 / 40, error_m_s=e)
            for st, e in ((1, 0.002), (2, 0.02), (3, 0.002), (4, 0.001))]
    run = _summarise("40hz", "carpet", 0, "finished", {"collisions": 0.0,
                                                       "min_clearance_m": 1.0},
                     np.zeros((0, 4)), flight, kinds, [], 0.0, caps)
    fast = run.segment("fast cruise")
    assert fast is not None and fast.flow_error_m_s == pytest.approx(0.05)
    assert fast.capture_error_m_s == pytest.approx(0.02)
    assert run.unflown_steps == [4] and fast.legs_unflown == 1
    hover_s, fast_s = 6.0 + 4 * 3.0 + 2 * 4.0, 2 * 2.2  # segment_mission's planned seconds
    assert run.flow_error_m_s == pytest.approx(
        (0.004 * hover_s + 0.05 * fast_s) / (hover_s + fast_s))
    assert run.capture_error_m_s == pytest.approx(
        (0.002 * hover_s + 0.02 * fast_s) / (hover_s + fast_s))
    # a slow cruise leg at 0.35 m/s (88 % of 0.4) is flown
    slow = _summarise("40hz", "carpet", 0, "finished", {"collisions": 0.0,
                                                        "min_clearance_m": 1.0},
                      np.zeros((0, 4)), samples(1, 0.35, 0.01), ["", "slow cruise"], [],
                      0.0, [])
    assert slow.unflown_steps == [] and slow.flow_error_m_s == pytest.approx(0.01)
