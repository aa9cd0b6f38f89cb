"""N-of-M sector filter, the reactive policy, its memory of obstacles out of view and the
safety gate."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard_agent.flight.avoidance import Avoidance, AvoidanceConfig, ObstacleReading
from onboard_agent.flight.clock import Clock
from onboard_agent.flight.obstacle_map import Pose2D
from onboard_agent.flight.offboard import Setpoint


class FakeTime(Clock):
    """A clock the test advances by hand (the real clock type, with settable time)."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t


def _feed(av: Avoidance, clock: FakeTime, probs: list[tuple[float, float, float]]) -> None:
    for p in probs:
        clock.t += 0.025
        av.update(ObstacleReading(clock.t, *p))


def test_n_of_m_with_hysteresis() -> None:
    clock = FakeTime()
    av = Avoidance(AvoidanceConfig(window=5, enter_votes=3, exit_votes=1), clock)
    _feed(av, clock, [(0, 0.9, 0), (0, 0.1, 0), (0, 0.9, 0)])
    assert av.blocked == (False, False, False)  # 2 of 5 votes
    _feed(av, clock, [(0, 0.8, 0)])
    assert av.blocked == (False, True, False)  # 3 of 5
    _feed(av, clock, [(0, 0.1, 0), (0, 0.1, 0), (0, 0.1, 0)])
    assert av.blocked[1]  # 2 votes left in the window (0.9, 0.8): hysteresis holds it
    _feed(av, clock, [(0, 0.1, 0)])
    assert not av.blocked[1]  # 1 vote left -> clear


def test_stale_or_missing_input_blocks_everything() -> None:
    clock = FakeTime()
    av = Avoidance(AvoidanceConfig(max_age_s=0.5), clock)
    assert av.blocked == (True, True, True)
    _feed(av, clock, [(0, 0, 0)])
    assert av.blocked == (False, False, False)
    clock.t += 0.6
    assert av.blocked == (True, True, True)
    assert av.gate(Setpoint(vx=1.0)).vx == 0.0


def test_non_finite_probability_counts_as_obstacle() -> None:
    clock = FakeTime()
    av = Avoidance(AvoidanceConfig(window=3, enter_votes=2, exit_votes=0), clock)
    _feed(av, clock, [(0, math.nan, 0), (0, 2.0, 0)])
    assert av.blocked[1]


def test_policy_forward_then_turn_toward_freer_side() -> None:
    clock = FakeTime()
    av = Avoidance(AvoidanceConfig(window=3, enter_votes=2, exit_votes=0,
                                   turn_rate_deg_s=30), clock)
    _feed(av, clock, [(0.0, 0.1, 0.0)] * 3)
    d = av.decide(0.5)
    assert d.action == "forward" and d.setpoint == Setpoint(vx=0.5)
    _feed(av, clock, [(0.9, 0.9, 0.1)] * 3)  # left and center blocked
    d = av.decide(0.5)
    assert d.action == "stop_turn_right" and d.setpoint.vx == 0.0
    assert d.setpoint.yaw_rate == math.radians(30) and d.probs == (0.9, 0.9, 0.1)
    _feed(av, clock, [(0.1, 0.9, 0.9)] * 3)
    d = av.decide(0.5)
    assert d.action == "stop_turn_left" and d.setpoint.yaw_rate < 0
    # the decisions were logged with the probabilities behind them
    assert [x.action for x in av.log] == ["forward", "stop_turn_right", "stop_turn_left"]


@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(-1, 1), st.floats(-1, 1),
       st.tuples(st.booleans(), st.booleans(), st.booleans()))
def test_gate_never_moves_into_a_blocked_sector(vx: float, vy: float, vz: float, r: float,
                                                blocked: tuple[bool, bool, bool]) -> None:
    clock = FakeTime()
    av = Avoidance(AvoidanceConfig(window=1, enter_votes=1, exit_votes=0), clock)
    _feed(av, clock, [tuple(0.9 if b else 0.0 for b in blocked)])  # type: ignore[list-item]
    out = av.gate(Setpoint(vx, vy, vz, r))
    if blocked[1]:
        assert out.vx <= 0
    if blocked[0]:
        assert out.vy >= 0
    if blocked[2]:
        assert out.vy <= 0
    assert (out.vz, out.yaw_rate) == (vz, r)
    if not any(blocked):
        assert out == Setpoint(vx, vy, vz, r)


def test_policy_veers_away_from_a_blocked_side_and_slows_in_a_corridor() -> None:
    clock = FakeTime()
    cfg = AvoidanceConfig(window=3, enter_votes=2, exit_votes=0, side_speed_factor=0.6,
                          veer_m_s=0.2, veer_turn_deg_s=15)
    av = Avoidance(cfg, clock)
    _feed(av, clock, [(0.9, 0.1, 0.0)] * 3)  # a panel end on the left, the way ahead clear
    d = av.decide(0.5)
    assert d.action == "veer_right"
    assert d.setpoint.vx == pytest.approx(0.3) and d.setpoint.vy == pytest.approx(0.2)
    assert d.setpoint.yaw_rate == pytest.approx(math.radians(15))
    _feed(av, clock, [(0.0, 0.1, 0.9)] * 3)
    # the panel end just left the left sector: it is beside the vehicle now, out of view, so
    # no veer toward it for flank_hold_s (straight on, slower), and the gate agrees
    d = av.decide(0.5)
    assert d.action == "forward" and d.setpoint == Setpoint(vx=pytest.approx(0.3))
    assert av.gate(Setpoint(vx=0.3, vy=-0.2)).vy == 0.0
    _feed(av, clock, [(0.0, 0.1, 0.9)] * (round(cfg.flank_hold_s / 0.025) + 5))  # 25 ms apart
    d = av.decide(0.5)
    assert d.action == "veer_left" and d.setpoint.vy < 0 and d.setpoint.yaw_rate < 0
    # the gate agrees: the veer never points into the blocked side
    assert av.gate(d.setpoint) == d.setpoint
    _feed(av, clock, [(0.9, 0.1, 0.9)] * 3)  # a corridor: slower, straight on
    d = av.decide(0.5)
    assert d.action == "forward" and d.setpoint == Setpoint(vx=pytest.approx(0.3))
    # a slow mission is never sped up by the veer
    _feed(av, clock, [(0.9, 0.1, 0.0)] * (round(cfg.flank_hold_s / 0.025) + 5))
    d = av.decide(0.1)
    assert d.action == "veer_right"
    assert math.hypot(d.setpoint.vx, d.setpoint.vy) <= 0.1 + 1e-12


def _pose_source(pose: list[Pose2D]) -> Callable[[], Pose2D]:
    return lambda: pose[0]


def test_policy_turns_away_from_a_remembered_obstacle_it_no_longer_sees() -> None:
    """A panel end seen in the left sector at 0.6 m, 30 deg; the vehicle turns and slides on
    until the end is beside its path, out of the sectors' view. The center is clear, but the
    end lies in the strip ahead: no forward motion (policy and gate) until the vehicle has
    turned far enough. A remembered point the radar has in view again is left to the live
    sectors, unless it is nearer than the returns the radar uses."""
    clock = FakeTime()
    pose: list[Pose2D] = [(0.0, 0.0, 0.0)]
    cfg = AvoidanceConfig(window=3, enter_votes=2, exit_votes=0, memory_s=4.0)
    av = Avoidance(cfg, clock, pose=_pose_source(pose))
    n_end, e_end = 0.6 * math.cos(math.radians(-30)), 0.6 * math.sin(math.radians(-30))
    none = np.empty((0, 2))
    for _ in range(3):
        clock.t += 0.025
        # the vehicle is at the origin facing north: body (forward, right) = (north, east)
        av.update(ObstacleReading(clock.t, 0.95, 0.1, 0.0, (np.array([[n_end, e_end]]),
                                                            none, none)))
    assert av.blocked == (True, False, False)

    def place(heading: float, ahead: float, left: float) -> None:
        """Put the vehicle so that the end is ``ahead`` / ``left`` of it (m)."""
        fwd, right = (math.cos(heading), math.sin(heading)), (-math.sin(heading),
                                                               math.cos(heading))
        pose[0] = (n_end - ahead * fwd[0] + left * right[0],
                   e_end - ahead * fwd[1] + left * right[1], heading)

    heading = math.radians(40)
    place(heading, 0.2, 0.25)  # 51 deg left of the nose, 0.32 m away: out of view
    for _ in range(3):
        clock.t += 0.025
        av.update(ObstacleReading(clock.t, 0.0, 0.1, 0.0, (none, none, none)))
    assert av.blocked == (False, False, False)
    d = av.decide(0.4)
    assert d.action == "path_turn_right" and d.setpoint.vx == 0 and d.setpoint.yaw_rate > 0
    assert av.gate(Setpoint(vx=0.4)) == Setpoint()
    assert av.gate(Setpoint(vx=-0.2)) == Setpoint(vx=-0.2)  # backing away is allowed
    assert av.gate(Setpoint(yaw_rate=0.5)) == Setpoint(yaw_rate=0.5)  # turning in place too
    pose[0] = (pose[0][0], pose[0][1], heading + math.radians(40))  # turned on: strip free
    d = av.decide(0.4)  # the left side is still occupied (flank hold): veer away, moving on
    assert d.action == "veer_right" and d.setpoint.vx > 0
    place(heading, 0.45, 0.15)  # 18 deg left, 0.47 m: in view, the live sectors decide
    assert math.isnan(av.path_blocked(0.4, 0.0))
    place(heading, 0.3, 0.1)  # in view but 0.32 m away, nearer than the returns used
    assert av.path_blocked(0.4, 0.0) == pytest.approx(-0.1, abs=0.04)
    clock.t += cfg.memory_s + 0.1  # forgotten: the end no longer blocks
    for _ in range(3):
        clock.t += 0.025
        av.update(ObstacleReading(clock.t, 0.0, 0.1, 0.0, (none, none, none)))
    assert av.decide(0.4).action == "forward"


def test_no_pose_no_memory_and_clear_sectors_add_nothing() -> None:
    clock = FakeTime()
    pt = np.array([[0.4, 0.0]])
    av = Avoidance(AvoidanceConfig(window=1, enter_votes=1, exit_votes=0), clock)
    clock.t += 0.025
    av.update(ObstacleReading(clock.t, 0.0, 0.9, 0.0, (pt, pt, pt)))
    assert av.map.points(clock.t).size == 0  # no pose source
    pose: list[Pose2D] = [(0.0, 0.0, 0.0)]
    av = Avoidance(AvoidanceConfig(window=1, enter_votes=1, exit_votes=0), clock,
                   pose=_pose_source(pose))
    clock.t += 0.025
    av.update(ObstacleReading(clock.t, 0.0, 0.1, 0.0, (pt, pt, pt)))  # nothing blocked
    assert av.map.points(clock.t).size == 0
    clock.t += 0.025
    av.update(ObstacleReading(clock.t, 0.0, 0.9, 0.0, (pt, pt * 2, pt)))  # center blocked
    np.testing.assert_allclose(av.map.points(clock.t), [[0.8, 0.0]])


def test_a_miss_in_view_does_not_forget_a_remembered_surface() -> None:
    """Arena seed 0's regression (a clear sector forgot the points in its wedge, 2026-12-25):
    a metal panel end seen in the left sector at 0.6 m, 30 deg, then read clear for a whole
    vote window while it was still there (a specular edge at a grazing angle returns little),
    then passed beside the path, out of view: the forgotten end let the vehicle on to 0.17 m
    of the panel (0.49 m with the memory kept). A clear reading is no proof of free space;
    only the memory's age forgets."""
    clock = FakeTime()
    pose: list[Pose2D] = [(0.0, 0.0, 0.0)]
    cfg = AvoidanceConfig(window=3, enter_votes=2, exit_votes=0, memory_s=4.0)
    av = Avoidance(cfg, clock, pose=_pose_source(pose))
    end = np.array([[0.6 * math.cos(math.radians(-30)), 0.6 * math.sin(math.radians(-30))]])
    none = np.empty((0, 2))
    for _ in range(3):
        clock.t += 0.025
        av.update(ObstacleReading(clock.t, 0.95, 0.1, 0.0, (end, none, none)))
    assert av.blocked == (True, False, False)
    for _ in range(2 * cfg.window):  # missed where it was seen, in the left sector's wedge
        clock.t += 0.025
        av.update(ObstacleReading(clock.t, 0.05, 0.1, 0.0, (none, none, none)))
    assert av.blocked == (False, False, False)
    heading = math.radians(40)  # turned right and slid on: the end 51 deg left, 0.32 m away
    fwd, right = (math.cos(heading), math.sin(heading)), (-math.sin(heading), math.cos(heading))
    n_end, e_end = end[0]
    pose[0] = (n_end - 0.2 * fwd[0] + 0.25 * right[0], e_end - 0.2 * fwd[1] + 0.25 * right[1],
               heading)
    assert av.gate(Setpoint(vx=0.4)) == Setpoint()
