"""The demo's own mission for long runs (``batmobility demo --duration``): split into legal
steps, never refused by the flight schema it is flown with."""

from __future__ import annotations

import pytest

from batmobility.demo import default_mission
from onboard_agent.errors import UserError
from onboard_agent.flight.mission import MissionLimits, mission_from_dict, step_seconds
from onboard_agent.radar.profile import load_profile


@pytest.mark.parametrize("duration_s", [30.0, 120.0, 600.0, 3600.0])
def test_long_demo_runs_are_split_into_legal_steps(duration_s: float) -> None:
    # `demo --duration 600` once failed at once: "explore duration 575 s exceeds
    # limits.max_step_s 300"
    v_max = load_profile("40hz").down.v_max_m_s
    mission = mission_from_dict(default_mission(duration_s), "demo", v_max)
    explore = [s for s in mission.steps if s.type == "explore"]
    assert all(s.duration_s <= MissionLimits().max_step_s for s in explore)
    assert sum(s.duration_s for s in explore) == pytest.approx(max(5.0, duration_s - 25.0))
    assert sum(step_seconds(s) for s in mission.steps) <= mission.limits.max_duration_s


def test_a_demo_longer_than_any_mission_is_refused_with_the_reason() -> None:
    with pytest.raises(UserError, match=r"--duration 8000 s: the mission would last 7999 s"):
        default_mission(8000.0)
