"""Collision avoidance from forward-radar obstacle probabilities (the paper's policy).

Input: :class:`ObstacleReading` — ``(p_left, p_center, p_right)`` in [0, 1] for the sectors
of ARCHITECTURE 4.2 with the clock time ``t`` (s) of the radar frame. Each sector goes
through an N-of-M filter with hysteresis (:class:`AvoidanceConfig`): it becomes *blocked*
when at least ``enter_votes`` of the last ``window`` readings are >= ``threshold`` and
*clear* again only when at most ``exit_votes`` are. A non-finite probability counts as an
obstacle, and no reading for ``max_age_s`` blocks every sector (unknown = unsafe).

Output (:meth:`Avoidance.decide`): the paper's reactive policy as a body-frame velocity +
yaw-rate :class:`~onboard_agent.flight.offboard.Setpoint` — forward at ``speed`` while the
center is clear; otherwise stop and turn toward the freer side (lower mean probability; the
previous turn direction is kept while both sides stay blocked). Added to the paper's policy:
while the center is clear but one side is blocked, it slows to ``side_speed_factor`` and
veers away from that side (``veer_m_s`` sideways, ``veer_turn_deg_s`` yaw), so that the end
of a panel passed nearly edge-on is not clipped once it leaves the sectors' +-45 deg; with
both sides blocked (a corridor) it only slows. A side sector that has just cleared while the
vehicle moves on is usually an obstacle passing beside it, out of the radar's view, so it
counts as *occupied* for ``flank_hold_s`` more: the policy never veers toward an occupied side
(with both sides occupied it goes straight on, slower). :meth:`Avoidance.gate` is the
safety gate applied to every setpoint sent to PX4: forward motion is zeroed while the center
is blocked, and sideways motion toward an occupied side is zeroed, whatever the mission says.
Decisions are logged (``logging`` and :attr:`Avoidance.log`) with the probabilities behind them.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from dataclasses import dataclass, replace

from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.flight.offboard import Setpoint

log = logging.getLogger(__name__)
SECTORS = ("left", "center", "right")


class AvoidanceConfig(BaseModel):
    """Threshold and frame aggregation of the avoidance policy."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    threshold: float = Field(default=0.5, gt=0, lt=1, description="p >= this is an obstacle vote")
    window: int = Field(default=5, ge=1, le=50, description="M: readings considered")
    enter_votes: int = Field(default=3, ge=1, le=50, description="N: votes to become blocked")
    exit_votes: int = Field(default=1, ge=0, le=49, description="votes at or below: clear again")
    max_age_s: float = Field(default=0.5, gt=0, le=5, description="older input = all blocked")
    turn_rate_deg_s: float = Field(default=30.0, gt=0, le=180, description="turn when blocked")
    side_speed_factor: float = Field(
        default=0.6, gt=0, le=1, description="forward speed fraction while a side is blocked")
    veer_m_s: float = Field(
        default=0.2, ge=0, le=1, description="sideways speed away from a blocked side, m/s")
    veer_turn_deg_s: float = Field(
        default=15.0, ge=0, le=90, description="yaw rate away from a blocked side, deg/s")
    flank_hold_s: float = Field(
        default=1.5, ge=0, le=10,
        description="a side that just cleared counts as occupied this long, s")

    @model_validator(mode="after")
    def _votes(self) -> AvoidanceConfig:
        if self.enter_votes > self.window:
            raise ValueError(f"enter_votes {self.enter_votes} exceeds window {self.window}")
        if self.exit_votes >= self.enter_votes:
            raise ValueError(
                f"exit_votes {self.exit_votes} must be below enter_votes {self.enter_votes}"
            )
        return self


@dataclass(frozen=True)
class ObstacleReading:
    """Obstacle probabilities of one forward-radar frame at clock time ``t`` (s)."""

    t: float
    p_left: float
    p_center: float
    p_right: float

    @property
    def probs(self) -> tuple[float, float, float]:
        return (self.p_left, self.p_center, self.p_right)


@dataclass(frozen=True)
class Decision:
    """What the policy chose and why (probabilities of the newest reading)."""

    t: float
    action: str  # forward | veer_left | veer_right | stop_turn_left | stop_turn_right | stop
    blocked: tuple[bool, bool, bool]
    probs: tuple[float, float, float]
    setpoint: Setpoint


class Avoidance:
    """N-of-M sector filter, reactive policy and safety gate (thread-safe)."""

    def __init__(self, config: AvoidanceConfig | None = None, clock: Clock | None = None,
                 log_size: int = 200) -> None:
        self.config = config or AvoidanceConfig()
        self.clock = clock or WallClock()
        self._votes = [deque[bool](maxlen=self.config.window) for _ in SECTORS]
        self._blocked = [False, False, False]
        self._flank_until = [-math.inf, -math.inf, -math.inf]  # (left, -, right) clock s
        self._means = [0.0, 0.0, 0.0]
        self._last: ObstacleReading | None = None
        self._turn = 1.0  # +1 right, -1 left
        self._lock = threading.Lock()
        self.log: deque[Decision] = deque(maxlen=log_size)
        self._last_action = ""

    def update(self, reading: ObstacleReading) -> tuple[bool, bool, bool]:
        """Fold one reading in; returns the blocked state (left, center, right)."""
        c = self.config
        with self._lock:
            for i, p in enumerate(reading.probs):
                ok = math.isfinite(p) and 0.0 <= p <= 1.0
                self._votes[i].append(not ok or p >= c.threshold)
                n = sum(self._votes[i])
                if not self._blocked[i] and n >= c.enter_votes:
                    self._blocked[i] = True
                elif self._blocked[i] and n <= c.exit_votes:
                    self._blocked[i] = False
                    self._flank_until[i] = reading.t + c.flank_hold_s
                q = p if ok else 1.0
                self._means[i] = 0.7 * self._means[i] + 0.3 * q
            self._last = reading
            return self.blocked

    @property
    def stale(self) -> bool:
        last = self._last
        return last is None or self.clock.now() - last.t > self.config.max_age_s

    @property
    def blocked(self) -> tuple[bool, bool, bool]:
        """Blocked sectors now; all True while the input is stale."""
        if self.stale:
            return (True, True, True)
        b = self._blocked
        return (b[0], b[1], b[2])

    @property
    def occupied(self) -> tuple[bool, bool]:
        """(left, right): the side sector is blocked or cleared less than ``flank_hold_s``
        ago (see the module docstring); both True while the input is stale."""
        left, _, right = self.blocked
        now = self.clock.now()
        return (left or now < self._flank_until[0], right or now < self._flank_until[2])

    def decide(self, speed_m_s: float) -> Decision:
        """The explore policy: forward while the center is clear (slower, veering away from an
        occupied side), else stop and turn. The horizontal speed never exceeds ``speed_m_s``."""
        left, center, right = self.blocked
        occ_left, occ_right = self.occupied
        c = self.config
        rate = math.radians(c.turn_rate_deg_s)
        with self._lock:
            if not center and occ_left == occ_right:
                action = "forward"
                sp = Setpoint(vx=speed_m_s * (c.side_speed_factor if occ_left else 1.0))
            elif not center:
                self._turn = away = 1.0 if occ_left else -1.0  # +1: veer right (FRD body)
                action = "veer_right" if occ_left else "veer_left"
                vx = speed_m_s * c.side_speed_factor
                vy = min(c.veer_m_s, math.sqrt(max(speed_m_s**2 - vx**2, 0.0)))  # |v| <= speed
                sp = Setpoint(vx=vx, vy=away * vy,
                              yaw_rate=away * math.radians(c.veer_turn_deg_s))
            else:
                if left and not right:
                    self._turn = 1.0
                elif right and not left:
                    self._turn = -1.0
                elif not (left and right):
                    self._turn = 1.0 if self._means[2] <= self._means[0] else -1.0
                action = "stop_turn_right" if self._turn > 0 else "stop_turn_left"
                sp = Setpoint(yaw_rate=self._turn * rate)
            probs = self._last.probs if self._last else (math.nan,) * 3
        d = Decision(self.clock.now(), action, (left, center, right), probs, sp)
        self._record(d)
        return d

    def gate(self, sp: Setpoint) -> Setpoint:
        """Zero forward motion into a blocked center and sideways motion into an occupied
        side."""
        left, center, right = self.blocked
        occ_left, occ_right = self.occupied
        out = sp
        if center and out.vx > 0:
            out = replace(out, vx=0.0)
        if (occ_left and out.vy < 0) or (occ_right and out.vy > 0):
            out = replace(out, vy=0.0)
        if out != sp:
            probs = self._last.probs if self._last else (math.nan,) * 3
            self._record(Decision(self.clock.now(), "stop", (left, center, right), probs, out))
        return out

    def _record(self, d: Decision) -> None:
        if d.action != self._last_action:
            log.info("avoidance %s: blocked=%s p=(%.2f, %.2f, %.2f)", d.action, d.blocked,
                     *d.probs)
            self._last_action = d.action
            self.log.append(d)
