"""What the agent tells the station about the vehicle."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.quaternion import Quaternion

from onboard_agent.flight.telemetry import VehicleState
from onboard_agent.runtime.station_telemetry import estimate_pose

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
