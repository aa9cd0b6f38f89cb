"""What the agent tells the station about the vehicle."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.quaternion import Quaternion

from onboard_agent import protocol as proto
from onboard_agent.flight.avoidance import Decision
from onboard_agent.flight.offboard import Setpoint
from onboard_agent.flight.telemetry import VehicleState
from onboard_agent.runtime.station_telemetry import avoidance, estimate_pose

angle = st.floats(-1.4, 1.4)


@given(roll=angle, pitch=angle, yaw=st.floats(-3.1, 3.1))
def test_the_pose_carries_px4s_whole_attitude(roll: float, pitch: float, yaw: float) -> None:
    # the Vehicle panel and the 3D view read roll and pitch from it (they were always 0)
    s = VehicleState(x=1.0, y=2.0, z=-1.0, roll=roll, pitch=pitch, yaw=yaw, t_position=0.0)
    pose = estimate_pose(s)
    assert pose is not None and pose.position == (1.0, 2.0, -1.0)
    want = Quaternion([roll, pitch, yaw]).q  # pymavlink's ZYX Euler -> (w, x, y, z)
    got = np.asarray(pose.q_wxyz)
    assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-9


def test_avoidance_carries_the_decision_the_setpoint_and_the_memory() -> None:
    none = avoidance(None, None, np.empty((0, 2)))
    assert (none.action, none.vx, none.memory) == ("none", 0.0, [])
    d = Decision(0.0, "stop_turn_left", (False, True, True), (0.1, 0.9, 0.8), Setpoint())
    pts = np.array([[0.5, 0.5]] * 3000 + [[1.0, 2.0], [np.nan, 0.0], [3.0, 5e4]])
    m = avoidance(d, Setpoint(vx=0.3, yaw_rate=-0.4), pts)
    assert m.action == "stop_turn_left" and m.reason == "blocked: center, right"
    assert (m.vx, m.yaw_rate) == (0.3, -0.4)
    # the newest cells, capped, and only finite points within the protocol's range
    assert len(m.memory) == proto.MEMORY_POINTS_MAX
    assert m.memory[-1] == (1.0, 2.0) and m.memory[-2] == (0.5, 0.5)
    back = proto.parse_agent_message(m.model_dump_json())
    assert back == m
