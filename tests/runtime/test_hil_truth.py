"""SIH ground truth over real UDP: HIL_STATE_QUATERNION bytes in, TrueState out."""

from __future__ import annotations

import math
import random
import socket
import time

import pytest
from helpers import free_port
from pymavlink.dialects.v20 import common as mavlink

from onboard_agent.sim.px4.hil_truth import (
    MSG_HIL_STATE_QUATERNION,
    SIH_DRAG_PER_S,
    G,
    HilTruth,
    quaternion_to_euler,
)

LAT0, LON0 = 47.3977418, 8.5455939  # PX4's default SITL home, deg


def _pitch_q(pitch: float) -> list[float]:
    """Nose-down ``-pitch`` rotation: body -z thrust tilts north for pitch < 0."""
    return [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]


def _encode(t: float, north: float, v_north: float, pitch: float) -> object:
    """HIL_STATE_QUATERNION as PX4 fills it: degE7 and cm/s truncated toward zero."""
    lat = LAT0 + math.degrees(north / 6_378_137.0)
    return mavlink.MAVLink_hil_state_quaternion_message(
        int(1e6 + t * 1e6), _pitch_q(pitch), 0.0, 0.0, 0.0, int(lat * 1e7), int(LON0 * 1e7),
        489_000, int(v_north * 100), 0, 0, 0, 0, 0, 0, 0)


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
    """Feed ``truth`` PX4's HIL_STATE_QUATERNION of a SIH vehicle cruising north at ``v_north``
    m/s (pitched to hold SIH's drag), encoded as PX4 does; return the velocity the renderers
    get after each message."""
    pitch = -math.atan(SIH_DRAG_PER_S * v_north / G)
    out = []
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        truth._update(_encode(t, v_north * t, v_north, pitch))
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


def _sih_hover(seconds: float, seed: int = 2) -> list[tuple[float, float, float, float]]:
    """A SIH hover's north axis at 250 Hz: pitch jitter (0.3 deg, 0.1 s correlation, plus a
    slow 0.05 deg, 3 s part), thrust tilted with it against SIH's linear drag; rows (t,
    north m, velocity m/s, pitch rad)."""
    rng = random.Random(seed)
    dt, fast, slow, v, p = 0.004, 0.0, 0.0, 0.0, 0.0
    rows = []
    for k in range(int(seconds / dt)):
        fast += -fast * dt / 0.1 + math.radians(0.3) * math.sqrt(2 * dt / 0.1) * rng.gauss(0, 1)
        slow += -slow * dt / 3.0 + math.radians(0.05) * math.sqrt(2 * dt / 3.0) * rng.gauss(0, 1)
        pitch = -(fast + slow)  # nose down = thrust north
        v += (G * math.tan(fast + slow) - SIH_DRAG_PER_S * v) * dt
        p += v * dt
        rows.append((k * dt, p, v, pitch))
    return rows


def test_hover_jitter_velocity_follows_the_attitude() -> None:
    # The radar renders the velocity the harness recovers and PX4 holds it: a hover's mm/s
    # jitter is below PX4's 1 cm/s resolution, so only the attitude can carry it. The
    # position-only observer erred by 7 mm/s rms here (more than the jitter's own 5 mm/s
    # share), the attitude-aided one by under 2.5 mm/s at SIH's default 25 Hz.
    rows = _sih_hover(120.0)
    truth = HilTruth(f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}")
    errs = []
    try:
        for t, p, v, pitch in rows[::10]:  # 25 Hz
            truth._update(_encode(t, p, v, pitch))
            if t > 20.0:
                errs.append(truth._state.velocity[0] - v)  # type: ignore[union-attr]
    finally:
        truth.close()
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert rms < 0.0025


def test_asks_sih_for_the_truth_rate() -> None:
    # SIH's startup script streams HIL_STATE_QUATERNION at 25 Hz; the harness asks for more
    port = free_port(socket.SOCK_DGRAM)
    truth = HilTruth(f"udpin:127.0.0.1:{port}", rate_hz=250.0).start()
    px4 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    got = None
    try:
        deadline = time.monotonic() + 3.0
        while got is None and time.monotonic() < deadline:
            sock.sendto(_encode(0.0, 0.0, 0.0, 0.0).pack(px4), ("127.0.0.1", port))  # type: ignore[attr-defined]
            try:
                data = sock.recv(512)
            except TimeoutError:
                continue
            for m in px4.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG":
                    got = m
    finally:
        truth.close()
        sock.close()
    assert got is not None
    assert (got.command, got.target_system, got.target_component) == (511, 1, 1)
    assert (got.param1, got.param2) == (MSG_HIL_STATE_QUATERNION, 4000.0)
