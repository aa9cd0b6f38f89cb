"""Failsafes of the onboard agent (the table in ``docs/flight.md``).

:meth:`Failsafes.evaluate` is called by the mission executor every control tick and returns
the most severe :class:`Action` with the reasons:

==============================  ======================================================
ground-station link lost        HOVER after ``gs_timeout_s``, LAND after ``gs_land_after_s``
radar stream lost / flow bad    quality 0 goes to PX4 (FlowSender keep-alive); HOVER after
                                ``flow_hover_after_s`` without good flow in the air, LAND
                                after ``flow_land_after_s`` (before PX4's 5 s dead-reckoning)
PX4 link lost                   STOP: stop commanding (PX4's COM_OBL_RC_ACT lands it)
obstacle ahead                  the avoidance gate stops forward motion (offboard guard)
invalid command / setpoint      rejected with a UserError before anything is sent
==============================  ======================================================

LAND is latched: once decided, the landing continues even if the cause clears.

During a commanded landing (``evaluate(landing=True)``, the mission's land step) the flow rule
does not act: the radar goes blind below its minimum range on every touchdown, and PX4's land
detector needs seconds more to call it (1 s per stage, 3 s while its range is invalid, after
the thrust has wound down), so a HOVER or an abort there would turn every normal landing
into a failed one. Descending is already the safe action; PX4 finishes it. The same holds
on the way up (``evaluate(taking_off=True)``) below :data:`BLIND_BELOW_M` above the ground:
PX4 ramps its thrust for MPC_TKO_RAMP_T (3 s) and reports "in air" seconds before the
vehicle leaves the ground, so a hover there would keep it on the ground for ever.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

from pydantic import BaseModel, ConfigDict, Field

from onboard_agent.flight.flow import FlowSender
from onboard_agent.flight.link import MavLink
from onboard_agent.flight.telemetry import Telemetry

BLIND_BELOW_M = 0.3  # the altimeter's 0.2 m minimum plus a margin, m above the ground


class Action(enum.IntEnum):
    """Failsafe actions, ordered by severity."""

    NONE = 0
    HOVER = 1
    LAND = 2
    STOP = 3


class FailsafeConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    gs_timeout_s: float = Field(default=3.0, gt=0, le=60, description="GS silent -> hover, s")
    gs_land_after_s: float = Field(default=20.0, gt=0, le=600, description="-> land, s")
    flow_hover_after_s: float = Field(default=0.5, gt=0, le=10, description="no good flow, s")
    flow_land_after_s: float = Field(default=3.0, gt=0, le=10, description="-> land, s")


class Failsafes:
    """Watches the GS link, the flow stream and the PX4 link."""

    def __init__(
        self,
        link: MavLink,
        telemetry: Telemetry,
        flow: FlowSender | None = None,
        gs_last_seen: Callable[[], float] | None = None,
        config: FailsafeConfig | None = None,
    ) -> None:
        self.link = link
        self.tel = telemetry
        self.flow = flow
        self.gs_last_seen = gs_last_seen
        self.config = config or FailsafeConfig()
        self.clock = link.clock
        self._latched_land = ""
        self._air_t = math.inf

    def evaluate(self, landing: bool = False,
                 taking_off: bool = False) -> tuple[Action, list[str]]:
        """The action to take now and why (most severe first); ``landing``: a commanded
        landing is under way, ``taking_off``: a take-off (the flow rule is off during a
        landing and below :data:`BLIND_BELOW_M` during a take-off, see the module doc)."""
        c = self.config
        now = self.clock.now()
        action, why = Action.NONE, []
        if not self.link.up:
            return Action.STOP, [f"PX4 link lost ({self.link.heartbeat_age_s:.1f} s without "
                                 f"heartbeat)"]
        if self._latched_land:
            action, why = Action.LAND, [self._latched_land]
        if self.gs_last_seen is not None:
            age = now - self.gs_last_seen()
            if age > c.gs_land_after_s:
                self._latched_land = f"ground station lost for {age:.1f} s: landing"
                action = max(action, Action.LAND)
                why.append(self._latched_land)
            elif age > c.gs_timeout_s:
                action = max(action, Action.HOVER)
                why.append(f"ground station lost for {age:.1f} s: hovering")
        s = self.tel.state
        blind_climb = taking_off and s.height_m < BLIND_BELOW_M
        if self.flow is not None and s.in_air and s.armed and not landing and not blind_climb:
            bad = now - max(self.flow.last_good_at, self._airborne_since(now))
            if bad > c.flow_land_after_s:
                self._latched_land = f"no valid flow for {bad:.1f} s: landing"
                action = max(action, Action.LAND)
                why.append(self._latched_land)
            elif bad > c.flow_hover_after_s:
                action = max(action, Action.HOVER)
                stale = " (radar stream lost)" if self.flow.stream_stale else ""
                why.append(f"no valid flow for {bad:.1f} s{stale}: hovering")
        else:
            self._air_t = math.inf
        return action, why

    def _airborne_since(self, now: float) -> float:
        """When this airborne period began (take-off grace: the radar is blind on the ground)."""
        if self._air_t == math.inf:
            self._air_t = now
        return self._air_t + 2.0
