"""Adaptive profile selection (``profile auto``): which profile fits what the vehicle does now.

:func:`choose` is a pure function of what the agent knows in flight (:class:`Situation`),
the candidate profiles' limits (:class:`ProfileFacts`), the configuration
(:class:`AutoProfileConfig`, the agent's ``[profile_auto]`` table) and a small
:class:`PolicyState` (current profile, time of the last switch, profiles avoided for poor
flow), which it updates. It returns a :class:`Choice` (profile + reason) or None (stay).

Rules, in order (docs/runtime.md, "Adaptive profile selection"):

1. never during a take-off, a landing or on the ground;
2. never within ``dwell_s`` of the previous switch;
3. the current profile is marked *degraded* (avoided for ``degraded_s``) when, over the
   last window, too few of its updates were valid, its model disagreed with the physics
   baseline, or too many updates were late (CPU headroom);
4. a profile is *eligible* when its flow model is present, the altitude lies inside its
   range limits, the speed (the larger of the commanded speed, with the mission steps of
   the next ``lookahead_s``, and the estimated speed) is at most ``speed_fit`` times its
   unambiguous velocity (``speed_exit`` for the current profile: hysteresis), and it is not
   degraded; a profile other than the current one must also fit the steps starting within
   ``lookahead_s + dwell_s`` (a switch holds it for ``dwell_s``, so a slower profile is never
   taken just before a step it could not fly);
5. the pick is the first eligible profile of the phase's preference list (``hold``,
   ``cruise``, ``approach``); with none eligible the current profile stays unless the speed
   does not fit it, then the eligible-by-limits profile with the largest unambiguous
   velocity is taken (when the speed fits no candidate, the one with the largest
   unambiguous velocity whose model and altitude fit: the closest to fitting);
6. a switch for preference alone (the current profile is still eligible) waits until the
   estimated speed is within ``settle_m_s`` of the step's commanded speed.

No numpy, no I/O in :func:`choose` (the configuration checks the candidates against the
shipped profiles once, at load): it runs on the agent's policy thread and in tests as is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard_agent.radar.profile import available_profiles

Phase = Literal["ground", "takeoff", "landing", "hold", "cruise", "approach"]
FLYING_PHASES: tuple[Phase, ...] = ("hold", "cruise", "approach")
"""Phases in which the policy may switch (never ground, take-off or landing)."""


FINEST_FIRST = ("15hz", "30hz", "40hz", "50hz")
"""Default preference in a hold and in cruise: the finest doppler first. In lockstep segment
missions (docs/results.md, "Fixed profiles vs auto", 2026-12-25) the flow error at capture
(each update against the true velocity over its chirps, what EKF2 fuses at the sample's
time) fell with the frame's length in the slow cruises on both floors (15 Hz 0.0070 m/s
against 50 Hz 0.0100-0.0103); beyond 1.62 m/s the speed rule leaves 40 / 50 Hz, and there
15 Hz read 3.5-4x worse than 40 Hz."""
FASTEST_FIRST = ("50hz", "40hz", "30hz", "15hz")
"""Default preference toward obstacles: the forward radar frames at the profile's rate, so
the fastest profile lets the avoidance decide soonest."""


class AutoProfileConfig(BaseModel):
    """``[profile_auto]``: the adaptive profile policy (units in each description)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    enabled: bool = Field(default=False, description="start in auto mode")
    candidates: list[str] = Field(
        default_factory=lambda: ["15hz", "30hz", "40hz", "50hz"], min_length=1,
        description="shipped profiles the policy may choose; only those whose model the agent "
        "preloaded (preload_profiles) are ever picked")
    period_s: float = Field(default=0.5, ge=0.1, le=5.0, description="policy period, s")
    window_s: float = Field(default=2.0, ge=0.5, le=30.0,
                            description="flow-quality / late-update window, s")
    dwell_s: float = Field(default=5.0, ge=1.0, le=600.0,
                           description="minimum time between two switches, s")
    lookahead_s: float = Field(
        default=1.0, ge=0.0, le=60.0,
        description="mission steps starting within this count toward the commanded speed, s "
        "(so the switch for a fast step happens in the hold before it: a switch takes about "
        "0.2 s to the first heatmap, plus the policy period of 0.5 s)")
    speed_fit: float = Field(
        default=0.95, gt=0.2, le=1.0,
        description="a profile fits a speed up to this fraction of its unambiguous velocity "
        "(the floor's radial speed is at most speed x sin(theta_max) = 0.87 speed)")
    speed_exit: float = Field(
        default=1.0, gt=0.2, le=1.0,
        description="the current profile is kept up to this fraction (hysteresis, >= speed_fit)")
    hold_speed_m_s: float = Field(
        default=0.2, ge=0.0, le=2.0,
        description="without a mission: below this estimated speed the vehicle holds, m/s")
    settle_m_s: float = Field(
        default=0.3, ge=0.0, le=5.0,
        description="a switch for preference alone waits until the estimated speed is within "
        "this of the current step's commanded speed (not while accelerating or braking), m/s")
    altitude_margin_m: float = Field(
        default=0.1, ge=0.0, le=2.0, description="kept inside each profile's range limits, m")
    min_valid_fraction: float = Field(
        default=0.6, ge=0.0, le=1.0,
        description="fewer valid updates than this fraction over the window: degraded")
    max_baseline_error_m_s: float = Field(
        default=0.3, gt=0.0, le=5.0,
        description="median |flow - physics baseline| above this over the window: degraded, m/s")
    max_late_fraction: float = Field(
        default=0.2, ge=0.0, le=1.0,
        description="more late updates than this fraction over the window: degraded")
    min_window_updates: int = Field(
        default=10, ge=1, le=10_000,
        description="quality rules wait for this many updates of the current profile")
    degraded_s: float = Field(default=30.0, ge=0.0, le=3600.0,
                              description="a degraded profile is avoided this long, s")
    prefer_hold: list[str] = Field(default_factory=lambda: list(FINEST_FIRST),
                                   min_length=1, description="preference order in a hold")
    prefer_cruise: list[str] = Field(default_factory=lambda: list(FINEST_FIRST),
                                     min_length=1, description="preference order in cruise")
    prefer_approach: list[str] = Field(
        default_factory=lambda: list(FASTEST_FIRST), min_length=1,
        description="preference order toward obstacles (explore, forward_until_blocked)")

    @model_validator(mode="after")
    def _check(self) -> AutoProfileConfig:
        if self.speed_exit < self.speed_fit:
            raise ValueError(f"speed_exit {self.speed_exit:g} must be >= speed_fit "
                             f"{self.speed_fit:g} (hysteresis)")
        for key in ("prefer_hold", "prefer_cruise", "prefer_approach"):
            extra = [p for p in getattr(self, key) if p not in self.candidates]
            if extra:
                raise ValueError(f"{key}: {', '.join(extra)} not among candidates "
                                 f"{', '.join(self.candidates)}")
        unknown = [p for p in self.candidates if p not in available_profiles()]
        if unknown:
            raise ValueError(f"candidates: {', '.join(unknown)} not shipped profiles "
                             f"({', '.join(available_profiles())})")
        if len(set(self.candidates)) != len(self.candidates):
            raise ValueError(f"candidates {self.candidates} name a profile twice")
        return self

    def preference(self, phase: Phase) -> list[str]:
        """The preference list of a flying phase."""
        if phase == "hold":
            return self.prefer_hold
        return self.prefer_approach if phase == "approach" else self.prefer_cruise


@dataclass(frozen=True)
class ProfileFacts:
    """What the policy needs of one candidate profile."""

    name: str
    update_rate_hz: float
    v_max_m_s: float  # unambiguous radial velocity of the downward radar, m/s
    min_altitude_m: float  # altitude limits of the downward radar, m
    max_altitude_m: float
    model_ok: bool  # its flow model file is present and loaded


@dataclass(frozen=True)
class Situation:
    """What the agent knows at time ``t_s`` (monotonic s). NaN = unknown."""

    t_s: float
    phase: Phase
    commanded_speed_m_s: float  # horizontal, current step and those within the lookahead
    estimated_speed_m_s: float  # PX4's horizontal velocity estimate
    altitude_m: float  # height above the ground
    step_speed_m_s: float = math.nan  # the current step's own commanded speed (NaN: none)
    committed_speed_m_s: float = math.nan  # commanded, steps within lookahead + dwell (NaN: =)
    updates: int = 0  # updates of the current profile in the window
    valid_fraction: float = math.nan  # of those, valid
    late_fraction: float = math.nan  # of those, late (frame complete -> sent > period)
    baseline_error_m_s: float = math.nan  # median |flow - physics baseline| in the window


@dataclass
class PolicyState:
    """The policy's memory: current profile, last switch, degraded profiles, last reason."""

    current: str
    last_switch_t: float = -math.inf
    degraded_until: dict[str, float] = field(default_factory=dict)
    reason: str = ""


@dataclass(frozen=True)
class Choice:
    profile: str
    reason: str


def _fits_speed(p: ProfileFacts, speed: float, fraction: float) -> bool:
    return not math.isfinite(speed) or speed <= fraction * p.v_max_m_s


def _fits_altitude(p: ProfileFacts, alt: float, margin: float) -> bool:
    if not math.isfinite(alt):
        return True
    return p.min_altitude_m + margin <= alt <= p.max_altitude_m - margin


def _degradation(s: Situation, cfg: AutoProfileConfig) -> str:
    """Why the current profile's flow is poor in the window ("" when it is not)."""
    if s.updates < cfg.min_window_updates:
        return ""
    if s.valid_fraction < cfg.min_valid_fraction:
        return (f"only {100 * s.valid_fraction:.0f} % of its updates valid "
                f"(< {100 * cfg.min_valid_fraction:.0f} %)")
    if s.baseline_error_m_s > cfg.max_baseline_error_m_s:
        return (f"flow disagrees with the physics baseline by {s.baseline_error_m_s:.2f} m/s "
                f"(> {cfg.max_baseline_error_m_s:g})")
    if s.late_fraction > cfg.max_late_fraction:
        return (f"{100 * s.late_fraction:.0f} % of its updates late "
                f"(> {100 * cfg.max_late_fraction:.0f} %, CPU headroom)")
    return ""


def _unsettled(s: Situation, cfg: AutoProfileConfig) -> bool:
    """The estimated speed is still far from the step's commanded one (no step: settled)."""
    return abs(s.estimated_speed_m_s - s.step_speed_m_s) > cfg.settle_m_s


def choose(s: Situation, facts: dict[str, ProfileFacts], state: PolicyState,
           cfg: AutoProfileConfig) -> Choice | None:
    """The profile to switch to now, with the reason, or None to stay (see module doc).

    On a Choice, ``state`` already records the switch (``current``, ``last_switch_t``)."""
    if s.phase not in FLYING_PHASES:
        return None
    if s.t_s - state.last_switch_t < cfg.dwell_s:
        return None
    cur = state.current
    why_bad = _degradation(s, cfg)
    if why_bad and cur in facts:
        state.degraded_until[cur] = s.t_s + cfg.degraded_s
    speed = max(s.commanded_speed_m_s, s.estimated_speed_m_s)
    committed = speed if math.isnan(s.committed_speed_m_s) else max(speed,
                                                                     s.committed_speed_m_s)

    def limits_ok(name: str) -> bool:
        p = facts.get(name)
        if p is None or not p.model_ok or not _fits_altitude(p, s.altitude_m,
                                                            cfg.altitude_margin_m):
            return False
        if name == cur:
            return _fits_speed(p, speed, cfg.speed_exit)
        return _fits_speed(p, committed, cfg.speed_fit)

    def eligible(name: str) -> bool:
        return limits_ok(name) and state.degraded_until.get(name, -math.inf) <= s.t_s

    pick = next((n for n in cfg.preference(s.phase) if eligible(n)), None)
    if pick is not None and pick != cur and eligible(cur) and _unsettled(s, cfg):
        return None  # a preference alone waits for the speed to settle
    beyond = False  # no candidate fits the speed: the closest to fitting is taken
    if pick is None:
        if limits_ok(cur):
            return None
        fitting = [facts[n] for n in cfg.candidates if limits_ok(n)]
        if not fitting:
            beyond = True
            fitting = [p for n in cfg.candidates if (p := facts.get(n)) is not None
                       and p.model_ok and _fits_altitude(p, s.altitude_m, cfg.altitude_margin_m)]
        if not fitting:
            return None
        pick = max(fitting, key=lambda p: (p.v_max_m_s, p.name == cur)).name
    if pick == cur:
        return None
    reason = _reason(s, speed, facts, cur, pick, why_bad, cfg, beyond)
    state.current, state.last_switch_t, state.reason = pick, s.t_s, reason
    return Choice(pick, reason)


def _reason(s: Situation, speed: float, facts: dict[str, ProfileFacts], cur: str, pick: str,
            why_bad: str, cfg: AutoProfileConfig, beyond: bool = False) -> str:
    p = facts[pick]
    head = f"{s.phase} at {speed:.2f} m/s, {s.altitude_m:.2f} m"
    old = facts.get(cur)
    if why_bad:
        because = f"{cur} degraded: {why_bad}"
    elif old is not None and not _fits_speed(old, speed, cfg.speed_exit):
        because = (f"{cur} v_max {old.v_max_m_s:.2f} m/s does not fit "
                   f"({100 * cfg.speed_exit:.0f} % = {cfg.speed_exit * old.v_max_m_s:.2f} m/s)")
    elif old is not None and not _fits_altitude(old, s.altitude_m, cfg.altitude_margin_m):
        because = (f"{cur} range {old.min_altitude_m:.2f}..{old.max_altitude_m:.2f} m does "
                   "not fit")
    else:
        because = f"{pick} is preferred for {s.phase}"
    verdict = ("has the largest v_max (no candidate fits "
               f"{100 * cfg.speed_fit:.0f} % of its v_max)" if beyond else "fits")
    return (f"{head}: {because}; {pick} (v_max {p.v_max_m_s:.2f} m/s, "
            f"{p.update_rate_hz:g} Hz) {verdict}")
