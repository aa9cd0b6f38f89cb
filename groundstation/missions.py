"""Mission checks at the station with the flight schema (:mod:`onboard_agent.flight.mission`),
before anything is sent to a vehicle. The speed limit depends on the profile's v_max, so a
check names the profile it used; the vehicle re-validates on upload and its ack has the final
word (its profile may have changed in between)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from onboard_agent.errors import ConfigError
from onboard_agent.flight.mission import mission_from_dict, step_seconds
from onboard_agent.radar.profile import Profile


class MissionCheck(BaseModel):
    valid: bool
    profile: str
    speed_limit_m_s: float | None = None
    steps: int = 0
    planned_duration_s: float | None = None
    problems: list[str]


def check_mission(
    doc: dict[str, Any], profile: Profile
) -> tuple[MissionCheck, dict[str, Any] | None]:
    """Validate ``doc`` against the flight schema with ``profile``'s v_max.

    Returns the check and the validated document (the parsed mission dumped back to JSON,
    defaults filled in: what a vehicle is sent), or None when it is invalid.
    """
    v_max = profile.down.v_max_m_s
    try:
        mission = mission_from_dict(doc, "mission", v_max)
    except ConfigError as exc:
        return MissionCheck(valid=False, profile=profile.name, problems=exc.problems), None
    check = MissionCheck(
        valid=True,
        profile=profile.name,
        speed_limit_m_s=mission.speed_limit(v_max),
        steps=len(mission.steps),
        planned_duration_s=sum(step_seconds(s) for s in mission.steps),
        problems=[],
    )
    return check, mission.model_dump(mode="json")
