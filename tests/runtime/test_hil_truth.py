"""SIH ground truth over real UDP: HIL_STATE_QUATERNION bytes in, TrueState out."""

from __future__ import annotations

import math
import socket
import time

import pytest
from helpers import free_port
from pymavlink.dialects.v20 import common as mavlink

from onboard_agent.sim.px4.hil_truth import HilTruth, quaternion_to_euler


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


def _fly(truth: HilTruth, v_north: float, seconds: float, rate_hz: float = 25.0) -> list[float]:
    """Feed ``truth`` PX4's HIL_STATE_QUATERNION of a vehicle moving north at ``v_north`` m/s,
    encoded as PX4 does (position to 1e-7 deg and velocity to cm/s, both truncated toward
    zero); return the velocity the renderers get after each message."""
    lat0, lon0 = 47.3977418, 8.5455939
    q = [1.0, 0.0, 0.0, 0.0]
    out = []
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        lat = lat0 + math.degrees(v_north * t / 6_378_137.0)
        msg = mavlink.MAVLink_hil_state_quaternion_message(
            int(1e6 + t * 1e6), q, 0.0, 0.0, 0.0, int(lat * 1e7), int(lon0 * 1e7), 489_000,
            int(v_north * 100), 0, 0, 0, 0, 0, 0, 0)
        truth._update(msg)
        out.append(truth.truth().velocity[0])
    return out


def test_slow_drift_reaches_the_renderer() -> None:
    # PX4 sends 5 mm/s as 0 cm/s; the radar must still see the drift (EKF2 flies on it)
    truth = HilTruth(f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}")
    try:
        v = _fly(truth, 0.005, 40.0)
    finally:
        truth.close()
    late = v[len(v) // 2:]
    assert sum(late) / len(late) == pytest.approx(0.005, abs=0.0005)
    assert all(0.0 < x < 0.01 for x in late)


def test_fast_motion_keeps_within_the_cm_s_it_was_sent_as() -> None:
    truth = HilTruth(f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}")
    try:
        v = _fly(truth, 0.437, 20.0)
    finally:
        truth.close()
    assert all(0.43 <= x < 0.44 for x in v)  # never outside what PX4's 43 cm/s allows
    assert v[-1] == pytest.approx(0.437, abs=0.001)  # and the millimetres come from position
