"""OPTICAL_FLOW_RAD / DISTANCE_SENSOR bytes for known motions, against PX4's conventions."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.flight import px4
from onboard_agent.flight.flow import FlowLimits, FlowMount, encode_flow, flow_sample

LIM = FlowLimits()
DT_US = 25_000  # 40 Hz


def _wire(vx: float, vy: float, r: float, q: int = 200, mount: FlowMount | None = None):
    """Encode, pack to bytes, parse the bytes back: what PX4 would decode."""
    enc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    s = flow_sample(123_456_789, vx, vy, r, q, DT_US, mount or FlowMount(), LIM)
    flow, dist = encode_flow(enc, s, LIM)
    raw = flow.pack(enc) + dist.pack(enc)
    dec = mavlink2.MAVLink(None)
    msgs = dec.parse_buffer(raw)
    assert [m.get_type() for m in msgs] == ["OPTICAL_FLOW_RAD", "DISTANCE_SENSOR"]
    return raw, msgs[0], msgs[1]


def test_forward_motion_is_positive_integrated_y() -> None:
    raw, f, d = _wire(vx=1.0, vy=0.0, r=2.0)
    assert raw[0] == 0xFD  # MAVLink 2
    assert struct.unpack_from("<I", raw, 7)[0] & 0xFFFFFF == 106  # msgid
    assert f.integrated_y == pytest.approx(1.0 * 0.025 / 2.0, rel=1e-6)
    assert f.integrated_x == pytest.approx(0.0, abs=1e-9)
    assert (f.integrated_xgyro, f.integrated_ygyro, f.integrated_zgyro) == (0.0, 0.0, 0.0)
    assert f.integration_time_us == DT_US and f.quality == 200
    assert f.distance == pytest.approx(2.0) and f.time_usec == 123_456_789
    assert d.current_distance == 200 and d.min_distance == 10 and d.max_distance == 1000
    assert d.orientation == px4.ORIENTATION_PITCH_270_DOWN == 25
    assert d.type == px4.DISTANCE_SENSOR_RADAR == 3
    assert d.covariance == 255 and d.signal_quality == 0
    assert d.time_boot_ms == 123_456


def test_moving_right_is_negative_integrated_x() -> None:
    _, f, _ = _wire(vx=0.0, vy=0.5, r=1.0)
    assert f.integrated_x == pytest.approx(-0.5 * 0.025, rel=1e-6)
    assert f.integrated_y == pytest.approx(0.0, abs=1e-9)


def test_yawing_in_place_sends_zero_flow() -> None:
    # A Doppler radar sees no translation while the vehicle yaws over one spot: zero velocity
    # -> zero flow and zero gyro fields (PX4 then sees a pure rotation-free sample).
    _, f, _ = _wire(vx=0.0, vy=0.0, r=1.5)
    assert (f.integrated_x, f.integrated_y) == (0.0, 0.0)
    assert f.quality == 200


@pytest.mark.parametrize(
    ("yaw", "flip", "body"),
    [(0, False, (1.0, 0.0)), (90, False, (0.0, 1.0)), (180, False, (-1.0, 0.0)),
     (270, False, (0.0, -1.0)), (0, True, (1.0, 0.0))],
)
def test_mount_maps_array_x(yaw: int, flip: bool, body: tuple[float, float]) -> None:
    m = FlowMount.model_validate({"yaw_deg": yaw, "flip": flip})
    assert m.array_to_body(1.0, 0.0) == pytest.approx(body)


def test_flip_mirrors_array_y() -> None:
    assert FlowMount(flip=True).array_to_body(0.0, 1.0) == pytest.approx((0.0, -1.0))
    # yaw 90: array X points right, so array +Y points backward (and forward when flipped)
    assert FlowMount(yaw_deg=90).array_to_body(0.0, 1.0) == pytest.approx((-1.0, 0.0))
    assert FlowMount(yaw_deg=90, flip=True).array_to_body(0.0, 1.0) == pytest.approx((1.0, 0.0))


def test_mounted_at_90_moving_along_array_x_reads_as_moving_right() -> None:
    _, f, _ = _wire(vx=0.4, vy=0.0, r=1.0, mount=FlowMount(yaw_deg=90))
    assert f.integrated_x == pytest.approx(-0.4 * 0.025, rel=1e-6)
    assert f.integrated_y == pytest.approx(0.0, abs=1e-9)


@given(
    st.floats(-3, 3), st.floats(-3, 3),
    st.sampled_from([0, 90, 180, 270]), st.booleans(),
)
def test_mount_round_trip_preserves_speed(vx: float, vy: float, yaw: int, flip: bool) -> None:
    m = FlowMount.model_validate({"yaw_deg": yaw, "flip": flip})
    b = m.array_to_body(vx, vy)
    assert math.hypot(*b) == pytest.approx(math.hypot(vx, vy), abs=1e-12)
    assert m.body_to_array(*b) == pytest.approx((vx, vy), abs=1e-12)


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.3, 5.0))
def test_flow_times_range_recovers_body_velocity(vx: float, vy: float, r: float) -> None:
    s = flow_sample(0, vx, vy, r, 255, DT_US, FlowMount(), LIM)
    dt = DT_US * 1e-6
    assert s.quality == 255
    assert s.integrated_y / dt * r == pytest.approx(vx, abs=1e-9)
    assert -s.integrated_x / dt * r == pytest.approx(vy, abs=1e-9)


BAD = [
    (math.nan, 0.0, 1.0, 200, DT_US),
    (0.0, math.inf, 1.0, 200, DT_US),
    (0.1, 0.0, math.nan, 200, DT_US),
    (0.1, 0.0, 0.05, 200, DT_US),  # below min range
    (0.1, 0.0, 50.0, 200, DT_US),  # above max range
    (6.0, 0.0, 2.0, 200, DT_US),  # above max speed
    (4.0, 0.0, 0.2, 200, DT_US),  # 20 rad/s above SENS_FLOW_MAXR
    (0.1, 0.0, 1.0, 300, DT_US),  # quality > 255
    (0.1, 0.0, 1.0, math.nan, DT_US),
    (0.1, 0.0, 1.0, 200, 0),  # no integration window
    (0.1, 0.0, 1.0, 200, 2_000_000),
]


@pytest.mark.parametrize("args", BAD)
def test_bad_input_sends_quality_zero_and_finite_fields(
    args: tuple[float, float, float, float, float],
) -> None:
    enc = mavlink2.MAVLink(None)
    vx, vy, r, q, dt_us = args
    s = flow_sample(1, vx, vy, r, q, dt_us, FlowMount(), LIM)
    assert s.quality == 0 and s.reason
    flow, dist = encode_flow(enc, s, LIM)
    f, d = mavlink2.MAVLink(None).parse_buffer(flow.pack(enc) + dist.pack(enc))
    assert f.quality == 0 and f.integrated_x == 0.0 and f.integrated_y == 0.0
    assert all(math.isfinite(v) for v in (f.integrated_x, f.integrated_y, f.distance))
    assert 0 <= f.integration_time_us < 1_000_000
    if not s.distance_valid:
        assert d.current_distance > d.max_distance and d.signal_quality == 1
        assert f.distance == -1.0
