"""SIH ground truth over real UDP: HIL_STATE_QUATERNION bytes in, TrueState out."""

from __future__ import annotations

import math
import socket
import time

from helpers import free_port
from pymavlink.dialects.v20 import common as mavlink

from onboard_agent.sim.hil_truth import HilTruth, quaternion_to_euler


def test_quaternion_to_euler_known_rotations() -> None:
    yaw90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    assert abs(quaternion_to_euler(yaw90)[2] - math.pi / 2) < 1e-9
    roll = math.radians(10)
    r, p, y = quaternion_to_euler((math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0))
    assert abs(r - roll) < 1e-9 and abs(p) < 1e-9 and abs(y) < 1e-9


def test_states_from_the_wire() -> None:
    port = free_port(socket.SOCK_DGRAM)
    truth = HilTruth(f"udpin:127.0.0.1:{port}").start()
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lat0, lon0 = 473977418, 85455939  # PX4's default SITL home (degE7)
    yaw = math.radians(30)
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    try:
        # first message = origin on the ground; then 1 m north, 1 m up, moving east at 0.5 m/s
        for lat, alt, ve in ((lat0, 488_000, 0), (lat0 + 90, 489_000, 50)):
            msg = mavlink.MAVLink_hil_state_quaternion_message(
                0, q, 0.0, 0.0, 0.2, lat, lon0, alt, 0, ve, 0, 0, 0, 0, 0, 0)
            sock.sendto(msg.pack(sender), ("127.0.0.1", port))
            time.sleep(0.1)
        assert truth.wait(2.0)
        deadline = time.monotonic() + 2.0
        while truth.messages < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        s = truth.truth()
    finally:
        truth.close()
        sock.close()
    assert truth.messages == 2
    n, e, d = s.position
    assert abs(n - 90e-7 * math.pi / 180 * 6_378_137.0) < 0.02  # 90 degE7 ~ 1.0 m north
    assert abs(d + 1.0) < 1e-6  # 1 m up (no vertical speed to extrapolate)
    assert abs(s.velocity[1] - 0.5) < 1e-9
    assert 0 <= e < 0.5 * 0.2 + 1e-9  # east: extrapolated at 0.5 m/s for at most 0.2 s
    assert abs(s.yaw - yaw) < 0.2 * 0.2 + 1e-6  # yaw rate 0.2 rad/s extrapolated too
    assert abs(s.yaw_rate - 0.2) < 1e-6  # float32 on the wire
    assert s.altitude_m > 0.9
