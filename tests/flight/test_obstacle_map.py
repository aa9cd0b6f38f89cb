"""The avoidance memory's geometry: body -> local frame placement, the swept strip, expiry
(the policy's use of it is tested in test_avoidance.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard_agent.flight.obstacle_map import ObstacleMap, Pose2D


def test_points_land_in_the_local_frame() -> None:
    m = ObstacleMap(memory_s=2.0, cell_m=0.01)
    # facing east (yaw +90 deg): 1 m forward is east, 0.5 m right is south
    m.add(0.0, np.array([[1.0, 0.0], [0.0, 0.5]]), (2.0, 3.0, math.pi / 2))
    got = sorted(map(tuple, m.points(0.0).round(6).tolist()))
    assert got == [(1.5, 3.0), (2.0, 4.0)]


def test_points_expire_after_memory_s() -> None:
    m = ObstacleMap(memory_s=2.0)
    m.add(0.0, np.array([[0.5, 0.0]]), (0.0, 0.0, 0.0))
    assert m.points(2.0).shape == (1, 2)
    assert m.points(2.01).shape == (0, 2)
    m.add(3.0, np.array([[0.7, 0.0]]), (0.0, 0.0, 0.0))  # adding also forgets old cells
    np.testing.assert_allclose(m.points(3.0), [[0.7, 0.0]])


@given(st.floats(-math.pi, math.pi), st.floats(-3, 3), st.floats(-3, 3),
       st.floats(0.01, 0.49), st.floats(-0.29, 0.29), st.floats(-math.pi, math.pi))
def test_strip_follows_the_motion_in_any_pose(yaw: float, n: float, e: float, along: float,
                                             across: float, motion: float) -> None:
    """A point placed ``along`` / ``across`` a body motion in direction ``motion`` (rad from
    the nose) is in that motion's strip at that across offset, not in the opposite motion's,
    and not in a strip narrower than its offset."""
    m = ObstacleMap(memory_s=5.0, cell_m=1e-4)
    f = along * math.cos(motion) - across * math.sin(motion)
    r = along * math.sin(motion) + across * math.cos(motion)
    pose: Pose2D = (n, e, yaw)
    m.add(0.0, np.array([[f, r]]), pose)
    d = (math.cos(motion), math.sin(motion))
    assert m.ahead(0.0, pose, d, reach_m=0.5, half_width_m=0.3) == pytest.approx(across,
                                                                                 abs=1e-3)
    assert math.isnan(m.ahead(0.0, pose, (-d[0], -d[1]), reach_m=0.5, half_width_m=0.3))
    if abs(across) > 0.01:
        assert math.isnan(m.ahead(0.0, pose, d, reach_m=0.5, half_width_m=abs(across) - 0.005))
