"""Collision avoidance from forward-radar obstacle probabilities (the paper's policy).

Input: :class:`ObstacleReading` — ``(p_left, p_center, p_right)`` in [0, 1] for the sectors
of architecture.md 4.2 with the clock time ``t`` (s) of the radar frame. Each sector goes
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
(with both sides occupied it goes straight on, slower).

Memory (with a pose source, :mod:`onboard_agent.flight.obstacle_map`): the surface returns
of every blocked sector (``ObstacleReading.returns``) are remembered for ``memory_s`` in the
local frame. A remembered point in the strip the vehicle would sweep (``path_reach_m`` ahead,
``path_half_width_m`` to either side of its centre) blocks that motion: with the center clear
the policy then stops and turns away from the point (``path_turn_left`` / ``path_turn_right``;
it keeps the direction of a turn already under way, so a corner does not make it turn back and
forth) and never veers into such a strip. This is what keeps the vehicle off an obstacle it has
turned or slid beside, out of the sectors' view.

:meth:`Avoidance.gate` is the safety gate applied to every setpoint sent to PX4: forward
motion is zeroed while the center is blocked, sideways motion toward an occupied side is
zeroed, and horizontal motion into a remembered point's strip is zeroed, whatever the
mission says. Decisions are logged (``logging`` and :attr:`Avoidance.log`) with the
probabilities behind them.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.flight.obstacle_map import ObstacleMap, Pose2D
from onboard_agent.flight.offboard import Setpoint
from onboard_agent.sectors import RETURNS_NEAR_M, SECTOR_NAMES

log = logging.getLogger(__name__)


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
    memory_s: float = Field(
        default=8.0, ge=0, le=30,
        description="blocked sectors' surface returns are remembered this long, s (0: off)")
    path_reach_m: float = Field(
        default=0.5, gt=0, le=3,
        description="a remembered point this far along a motion blocks it, m")
    path_half_width_m: float = Field(
        default=0.3, gt=0, le=2,
        description="... when nearer than this across the motion (vehicle radius + margin), m")
    view_deg: float = Field(
        default=45.0, ge=0, le=90,
        description="remembered points within this of the nose are left to the live sectors")
    view_near_m: float = Field(
        default=RETURNS_NEAR_M, ge=0, le=1,
        description="... unless nearer than this (the radar's returns there are not used)")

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
    returns: tuple[np.ndarray, ...] = ()  # per sector (K, 2) forward, right m; may be empty

    @property
    def probs(self) -> tuple[float, float, float]:
        return (self.p_left, self.p_center, self.p_right)


@dataclass(frozen=True)
class Decision:
    """What the policy chose and why (probabilities of the newest reading)."""

    t: float
    action: str  # forward | veer_left | veer_right | stop_turn_left | stop_turn_right |
    # path_turn_left | path_turn_right | stop
    blocked: tuple[bool, bool, bool]
    probs: tuple[float, float, float]
    setpoint: Setpoint


class Avoidance:
    """N-of-M sector filter, memory, reactive policy and safety gate (thread-safe).

    ``pose`` gives the vehicle's estimated (north, east, yaw) now, or None while unknown;
    without it nothing is remembered."""

    def __init__(self, config: AvoidanceConfig | None = None, clock: Clock | None = None,
                 log_size: int = 200, pose: Callable[[], Pose2D | None] | None = None) -> None:
        self.config = config or AvoidanceConfig()
        self.clock = clock or WallClock()
        self.pose = pose or (lambda: None)
        self.map = ObstacleMap(self.config.memory_s)
        self._votes = [deque[bool](maxlen=self.config.window) for _ in SECTOR_NAMES]
        self._blocked = [False, False, False]
        self._flank_until = [-math.inf, -math.inf, -math.inf]  # (left, -, right) clock s
        self._means = [0.0, 0.0, 0.0]
        self._last: ObstacleReading | None = None
        self._turn = 1.0  # +1 right, -1 left
        self._turning = False  # the last decision turned in place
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
            seen = [pts for pts, vote, b in zip(reading.returns, (v[-1] for v in self._votes),
                                                 self._blocked, strict=False) if vote and b]
        pose = self.pose() if seen and c.memory_s > 0 else None
        if pose is not None:
            for pts in seen:
                self.map.add(reading.t, pts, pose)
        return self.blocked

    def path_blocked(self, vx: float, vy: float) -> float:
        """Across-track offset (m, + right) of the remembered point nearest along the body
        motion (``vx`` forward, ``vy`` right; m/s) within the swept strip, NaN when free."""
        pose = self.pose()
        if pose is None or (vx == 0 and vy == 0):
            return math.nan
        c = self.config
        view = (math.radians(c.view_deg), c.view_near_m) if c.view_deg > 0 else None
        return self.map.ahead(self.clock.now(), pose, (vx, vy), c.path_reach_m,
                              c.path_half_width_m, view)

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
        """The explore policy: forward while the center and the remembered path ahead are
        clear (slower, veering away from an occupied side unless the veer's path holds a
        remembered point), else stop and turn. The horizontal speed never exceeds
        ``speed_m_s``."""
        left, center, right = self.blocked
        occ_left, occ_right = self.occupied
        c = self.config
        rate = math.radians(c.turn_rate_deg_s)
        ahead = self.path_blocked(1.0, 0.0) if not center else math.nan
        away = 1.0 if occ_left else -1.0  # +1: veer right (FRD body)
        vx = speed_m_s * c.side_speed_factor
        vy = away * min(c.veer_m_s, math.sqrt(max(speed_m_s**2 - vx**2, 0.0)))  # |v| <= speed
        veer = occ_left != occ_right and math.isnan(self.path_blocked(vx, vy))
        with self._lock:
            if not center and math.isfinite(ahead):
                if not self._turning:  # else keep turning the same way (no back and forth)
                    self._turn = -1.0 if ahead > 0 else 1.0
                action = "path_turn_right" if self._turn > 0 else "path_turn_left"
                sp = Setpoint(yaw_rate=self._turn * rate)
            elif not center and not veer:
                action = "forward"
                slow = occ_left or occ_right
                sp = Setpoint(vx=speed_m_s * (c.side_speed_factor if slow else 1.0))
            elif not center:
                self._turn = away
                action = "veer_right" if away > 0 else "veer_left"
                sp = Setpoint(vx=vx, vy=vy, yaw_rate=away * math.radians(c.veer_turn_deg_s))
            else:
                if left and not right:
                    self._turn = 1.0
                elif right and not left:
                    self._turn = -1.0
                elif not (left and right):
                    self._turn = 1.0 if self._means[2] <= self._means[0] else -1.0
                action = "stop_turn_right" if self._turn > 0 else "stop_turn_left"
                sp = Setpoint(yaw_rate=self._turn * rate)
            self._turning = "turn" in action
            probs = self._last.probs if self._last else (math.nan,) * 3
        d = Decision(self.clock.now(), action, (left, center, right), probs, sp)
        self._record(d)
        return d

    def gate(self, sp: Setpoint) -> Setpoint:
        """Zero forward motion into a blocked center, sideways motion into an occupied side
        and horizontal motion into a remembered point's strip."""
        left, center, right = self.blocked
        occ_left, occ_right = self.occupied
        out = sp
        if center and out.vx > 0:
            out = replace(out, vx=0.0)
        if (occ_left and out.vy < 0) or (occ_right and out.vy > 0):
            out = replace(out, vy=0.0)
        if math.isfinite(self.path_blocked(out.vx, out.vy)):
            out = replace(out, vx=0.0, vy=0.0)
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
