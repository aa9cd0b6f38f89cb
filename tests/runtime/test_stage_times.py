"""Stage durations of downward updates: order, skipped stages, the bounded window."""

from __future__ import annotations

import math

import pytest

from onboard_agent.runtime.stats import DOWN_STAGES, StageTimes


def test_durations_follow_the_stamps_and_a_skipped_stage_passes_its_time_on() -> None:
    st = StageTimes(4)
    # stamps (s): frame 0; ends 1 ms, 3 ms, 6 ms, (no inference), 10 ms, 15 ms
    row = st.add(0.0, (0.001, 0.003, 0.006, None, 0.010, 0.015))
    assert list(row[[0, 1, 2, 4, 5]]) == pytest.approx([1.0, 2.0, 3.0, 4.0, 5.0])
    assert math.isnan(row[3])
    p = st.percentiles(10)
    assert set(p) == set(DOWN_STAGES) - {"inference"}
    assert p["dsp"] == pytest.approx((3.0, 3.0))


def test_window_keeps_the_newest_updates_only() -> None:
    st = StageTimes(3)
    for k in range(10):  # hand-over k ms
        st.add(0.0, (k * 1e-3, None, None, None, None, None))
    p50, p99 = st.percentiles(100)["hand-over"]
    assert p50 == pytest.approx(8.0) and p99 == pytest.approx(8.98)  # 7, 8, 9 kept
    assert st.percentiles(1)["hand-over"] == pytest.approx((9.0, 9.0))
    assert StageTimes(5).percentiles(5) == {}
