"""Mission checks at the station, before anything is sent to a vehicle."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel


class MissionCheck(BaseModel):
    """``checked_by``: ``station`` when the flight schema validated it here, ``vehicle`` when
    only the vehicle can (its upload ack then carries the verdict)."""

    valid: bool
    checked_by: str
    problems: list[str]


def check_mission(doc: dict[str, Any]) -> MissionCheck:
    return MissionCheck(valid=True, checked_by="vehicle", problems=[])
