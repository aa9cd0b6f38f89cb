"""The agent's ``profile auto`` mode: reads the agent, asks :mod:`profile_policy`, switches.

:class:`AutoProfile` keeps the mode (``manual`` or ``auto``), builds a
:class:`~onboard_agent.runtime.profile_policy.Situation` from the agent's counters, its
newest downward update, PX4's telemetry and the running mission, and applies the policy's
:class:`~onboard_agent.runtime.profile_policy.Choice` through the agent's ``switch_to``.
Every switch is an event (source ``profile``) with its reason; it reaches the station's
event log and recording like any other event. :meth:`AutoProfile.tick` runs on the agent's
``profile-auto`` thread every ``period_s``; it never runs on the downward thread.
"""

from __future__ import annotations

import math
import statistics
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from onboard_agent.dsp.altitude import MIN_ALTITUDE_M
from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.flight.mission import (
    Explore,
    ForwardUntilBlocked,
    Land,
    Takeoff,
    Velocity,
    step_seconds,
)
from onboard_agent.radar.profile import Profile
from onboard_agent.runtime.profile_policy import (
    FLYING_PHASES,
    AutoProfileConfig,
    Phase,
    PolicyState,
    ProfileFacts,
    Situation,
    choose,
)

Mode = str  # "manual" | "auto"


def profile_facts(profile: Profile, model_ok: bool) -> ProfileFacts:
    """A profile's limits as the policy sees them (the downward radar's)."""
    down = profile.down
    return ProfileFacts(profile.name, profile.update_rate_hz, down.v_max_m_s, MIN_ALTITUDE_M,
                        down.usable_range_m, model_ok)


def step_phase(step: object) -> Phase:
    """The policy phase of a mission step."""
    if isinstance(step, Takeoff):
        return "takeoff"
    if isinstance(step, Land):
        return "landing"
    if isinstance(step, Explore | ForwardUntilBlocked):
        return "approach"
    return "cruise" if isinstance(step, Velocity) and step_speed(step) > 0 else "hold"


def step_speed(step: object) -> float:
    """Commanded horizontal speed of a mission step, m/s (0 for hover, turn, take-off)."""
    if isinstance(step, Velocity):
        return math.hypot(step.vx, step.vy)
    if isinstance(step, Explore | ForwardUntilBlocked):
        return step.speed_m_s
    return 0.0


def mission_phase(steps: Sequence[object], i: int, running: bool, elapsed_s: float,
                  lookahead_s: float) -> tuple[Phase, float]:
    """Phase of mission step ``i`` (a paused cruise holds) and the commanded speed, m/s: the
    step's own (0 when paused) and that of every step starting within ``lookahead_s`` (the
    step has run ``elapsed_s`` of its planned :func:`step_seconds`)."""
    phase = step_phase(steps[i])
    if not running and phase in ("cruise", "approach"):
        phase = "hold"
    speed = step_speed(steps[i]) if running else 0.0
    ahead = step_seconds(steps[i]) - elapsed_s
    for s in steps[i + 1:]:
        if ahead > lookahead_s:
            break
        speed = max(speed, step_speed(s))
        ahead += step_seconds(s)
    return phase, speed


@dataclass(frozen=True)
class _Sample:
    t: float
    updates: int
    valid: int
    late: int
    baseline_error: float


class AutoProfile:
    """Mode, window and policy state of ``profile auto`` (see module doc)."""

    def __init__(self, cfg: AutoProfileConfig, current: str, facts: dict[str, ProfileFacts],
                 switch: Callable[[str, str], None], event: Callable[[str, str, str], None]
                 ) -> None:
        self.cfg = cfg
        self.facts = facts
        self.mode: Mode = "auto" if cfg.enabled else "manual"
        self.state = PolicyState(current)
        self.reason = "auto on at start" if cfg.enabled else ""
        self._switch = switch  # (profile name, reason) -> switch the agent
        self._event = event
        self._lock = threading.Lock()
        self._window: deque[_Sample] = deque()
        self._step: tuple[int, float] = (-1, math.nan)  # mission step index, start time

    # ---- operator ------------------------------------------------------------------------
    def set_mode(self, mode: str, current: str, pin: str | None = None) -> dict[str, Any]:
        """``on`` / ``off`` / ``pin`` (pin: the caller switched to ``pin`` already)."""
        with self._lock:
            self.state.current = current
            if mode == "on":
                self.mode, self.reason = "auto", "operator turned auto on"
            else:
                self.mode = "manual"
                self.reason = (f"operator pinned {pin}" if pin else "operator turned auto off")
            self._window.clear()
        self._event("info", "profile", f"profile mode {self.mode}: {self.reason}")
        return {"mode": self.mode, "profile": current, "reason": self.reason}

    def switched(self, name: str, t: float) -> None:
        """The agent switched profile (any cause): the window restarts for the new one."""
        with self._lock:
            self.state.current = name
            self.state.last_switch_t = max(self.state.last_switch_t, t)
            self._window.clear()

    # ---- policy --------------------------------------------------------------------------
    def situation(self, t: float, counters: dict[str, int], telemetry: Any,
                  executor: Any, last_down: Any) -> Situation:
        """What the agent knows now: ``telemetry`` a flight.telemetry.VehicleState,
        ``executor`` the running MissionExecutor or None, ``last_down`` the newest
        DownUpdate or None."""
        phase, commanded, own, committed = self._mission(t, telemetry, executor)
        err = math.nan  # the model against physics: an ego-motion velocity is the physics
        if (last_down is not None and last_down.valid and last_down.source == "model"
                and last_down.baseline is not None):
            bx, by = last_down.baseline
            if math.isfinite(bx) and math.isfinite(by):
                err = math.hypot(last_down.vx - bx, last_down.vy - by)
        now = _Sample(t, counters.get("down_updates", 0), counters.get("down_valid", 0),
                      counters.get("down_late", 0), err)
        if phase in FLYING_PHASES:
            self._window.append(now)
        else:  # the quality rules judge flight: a climb's or a landing's updates would be
            self._window.clear()  # judged in the hold after it
        while self._window and self._window[0].t < t - self.cfg.window_s:
            self._window.popleft()
        first, last = (self._window[0], self._window[-1]) if self._window else (now, now)
        n = last.updates - first.updates
        errs = [s.baseline_error for s in self._window if math.isfinite(s.baseline_error)]
        return Situation(
            t_s=t, phase=phase, commanded_speed_m_s=commanded, step_speed_m_s=own,
            committed_speed_m_s=committed,
            estimated_speed_m_s=math.hypot(telemetry.vx, telemetry.vy),
            altitude_m=telemetry.height_m, updates=n,
            valid_fraction=(last.valid - first.valid) / n if n > 0 else math.nan,
            late_fraction=(last.late - first.late) / n if n > 0 else math.nan,
            baseline_error_m_s=statistics.median(errs) if errs else math.nan)

    def _mission(self, t: float, tel: Any, ex: Any) -> tuple[Phase, float, float, float]:
        """Phase, commanded speed (current step + steps within the lookahead), the current
        step's own commanded speed (NaN without a mission) and the commanded speed of the
        steps within the lookahead and the dwell (NaN without a mission)."""
        if tel.landed_state == px4.LANDED_TAKEOFF:  # PX4's word first, whatever the mission
            return "takeoff", 0.0, math.nan, math.nan
        if tel.landed_state == px4.LANDED_LANDING:
            return "landing", 0.0, math.nan, math.nan
        if not tel.in_air:
            return "ground", 0.0, math.nan, math.nan
        active = ex is not None and ex.state in ("running", "paused") and ex.step >= 0
        if not active:
            self._step = (-1, math.nan)
            speed = math.hypot(tel.vx, tel.vy)
            return (("hold" if speed < self.cfg.hold_speed_m_s else "cruise"), 0.0, math.nan,
                    math.nan)
        i = min(ex.step, len(ex.mission.steps) - 1)
        if self._step[0] != i:
            self._step = (i, t)
        running = ex.state == "running"
        steps, elapsed = ex.mission.steps, t - self._step[1]
        phase, speed = mission_phase(steps, i, running, elapsed, self.cfg.lookahead_s)
        _, committed = mission_phase(steps, i, running, elapsed,
                                     self.cfg.lookahead_s + self.cfg.dwell_s)
        return phase, speed, step_speed(steps[i]) if running else 0.0, committed

    def tick(self, t: float, counters: dict[str, int], telemetry: Any, executor: Any,
             last_down: Any) -> str | None:
        """One policy step; switches (through the agent) and returns the new profile, or
        None. A refused switch is an event and the profile is avoided like a degraded one."""
        with self._lock:
            if self.mode != "auto":
                return None
            s = self.situation(t, counters, telemetry, executor, last_down)
            old = self.state.current
            choice = choose(s, self.facts, self.state, self.cfg)
        if choice is None:
            return None
        self._event("info", "profile", f"auto {old} -> {choice.profile}: {choice.reason}")
        try:
            self._switch(choice.profile, choice.reason)
        except UserError as exc:  # a refused switch keeps flying the old profile
            with self._lock:
                self.state.current = old
                self.state.degraded_until[choice.profile] = t + self.cfg.degraded_s
            self._event("warning", "profile", f"auto switch to {choice.profile} failed, kept "
                                              f"{old}: {exc}")
            return None
        with self._lock:
            self.reason = choice.reason
            self._window.clear()
        return choice.profile
