"""Protocol v1: round trips (hypothesis), rejection of malformed messages, heatmap frames."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.heatmap_frame import (
    HEATMAP_HEADER,
    Heatmap,
    HeatmapKind,
    decode_heatmap,
    quantize,
)
from onboard_agent.protocol import (
    COMMAND_KINDS,
    MAX_TEXT_BYTES,
    PROTOCOL_VERSION,
    Ack,
    Aiding,
    Command,
    Event,
    Flow,
    Hello,
    Land,
    MissionAbort,
    MissionPause,
    MissionStart,
    MissionUpload,
    Obstacles,
    Pose,
    ProfileAuto,
    ProfileEdit,
    ProfileSwitch,
    ProtocolError,
    RecordingSwitch,
    VehicleState,
    encode,
    parse_agent_message,
    parse_station_message,
)

finite = st.floats(-50, 50, allow_nan=False)
prob = st.floats(0, 1, allow_nan=False)
times = st.floats(0, 4e9, allow_nan=False)


@given(
    t=times,
    frame=st.integers(0, 2**40),
    vx=finite,
    vy=finite,
    alt=st.floats(0, 100),
    q=st.integers(0, 255),
)
def test_flow_round_trip(t, frame, vx, vy, alt, q):
    msg = Flow(t=t, frame=frame, vx=vx, vy=vy, flow_x=0.5, flow_y=-0.5, altitude=alt, quality=q)
    assert parse_agent_message(encode(msg)) == msg


@given(p=st.tuples(prob, prob, prob), t=times)
def test_obstacles_round_trip(p, t):
    msg = Obstacles(t=t, frame=1, p_left=p[0], p_center=p[1], p_right=p[2])
    assert parse_agent_message(encode(msg)) == msg


@given(
    rows=st.integers(1, 64),
    cols=st.integers(1, 64),
    kind=st.sampled_from(list(HeatmapKind)),
    frame=st.integers(0, 2**32 - 1),
    seed=st.integers(0, 2**31),
)
@settings(max_examples=50)
def test_heatmap_round_trip(rows, cols, kind, frame, seed):
    px = np.random.default_rng(seed).integers(0, 256, (rows, cols), dtype=np.uint8)
    hm = Heatmap(kind, frame, 1.7e9, px, (10.0, 25.0), (-1.5, 1.5), (-60.0, 60.0))
    data = hm.encode()
    assert len(data) == HEATMAP_HEADER.size + rows * cols
    back = decode_heatmap(data)
    assert back.kind == kind and back.frame == frame and back.t == 1.7e9
    assert np.array_equal(back.pixels, px)
    assert back.value_range == (10.0, 25.0) and back.col_range == (-60.0, 60.0)


def test_heatmap_header_layout_is_fixed():
    """The browser decodes this layout by byte offset: pin it."""
    hm = Heatmap(HeatmapKind.FRONT, 7, 2.5, np.full((2, 3), 9, np.uint8), (0, 1), (0, 3), (-45, 45))
    data = hm.encode()
    assert HEATMAP_HEADER.size == 44
    assert data[:4] == b"BH" + bytes([PROTOCOL_VERSION, 2])
    assert struct.unpack_from("<I", data, 4)[0] == 7
    assert struct.unpack_from("<d", data, 8)[0] == 2.5
    assert struct.unpack_from("<HH", data, 16) == (2, 3)
    assert struct.unpack_from("<6f", data, 20) == (0, 1, 0, 3, -45, 45)
    assert data[44:] == bytes([9] * 6)


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda d: b"XX" + d[2:], "magic"),
        (lambda d: d[:2] + bytes([9]) + d[3:], "version"),
        (lambda d: d[:3] + bytes([7]) + d[4:], "kind"),
        (lambda d: d[:-1], "bytes"),
        (lambda d: d[:10], "shorter"),
        (lambda d: d[:16] + struct.pack("<H", 0) + d[18:], "rows"),
    ],
)
def test_bad_heatmap_frames_are_rejected(mutate, needle):
    good = Heatmap(HeatmapKind.DOWN_X, 1, 1.0, np.zeros((4, 4), np.uint8)).encode()
    with pytest.raises(ProtocolError, match=needle):
        decode_heatmap(mutate(good))


def test_quantize_maps_range_and_clips():
    out = quantize(np.array([-1.0, 0.0, 0.5, 1.0, 2.0]), 0.0, 1.0)
    assert out.dtype == np.uint8 and out.tolist() == [0, 0, 128, 255, 255]
    with pytest.raises(ProtocolError):
        quantize(np.zeros(2), 1.0, 1.0)


BASE_FLOW = {
    "type": "flow",
    "t": 1.0,
    "frame": 1,
    "vx": 0.1,
    "vy": 0.2,
    "flow_x": 0.1,
    "flow_y": 0.2,
    "altitude": 1.0,
    "quality": 200,
}


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"type": "warp"}, "does not match any of the expected tags"),
        ({"quality": 256}, "flow.quality"),
        ({"vx": "fast"}, "flow.vx"),
        ({"vx": True}, "flow.vx"),  # strict: a bool is not a number
        ({"altitude": -1}, "flow.altitude"),
        ({"extra": 1}, "flow.extra"),
        ({"t": None}, "flow.t"),
    ],
)
def test_malformed_agent_messages_name_the_field(change, needle):
    with pytest.raises(ProtocolError, match=needle):
        parse_agent_message(json.dumps({**BASE_FLOW, **change}))


def test_non_finite_and_oversized_are_rejected():
    with pytest.raises(ProtocolError):
        parse_agent_message(json.dumps(BASE_FLOW).replace("0.1,", "NaN,", 1))
    with pytest.raises(ProtocolError, match="exceeds"):
        parse_agent_message("x" * (MAX_TEXT_BYTES + 1))
    with pytest.raises(ProtocolError, match="JSON"):
        parse_agent_message("{not json")


def test_missing_field_is_named():
    data = dict(BASE_FLOW)
    del data["altitude"]
    with pytest.raises(ProtocolError, match=r"flow\.altitude: Field required"):
        parse_agent_message(json.dumps(data))


def test_every_command_round_trips_and_unknown_kinds_fail():
    bodies = [
        ProfileSwitch(profile="50hz"),
        ProfileEdit(profile={"name": "x"}),
        ProfileAuto(mode="pin", profile="40hz"),
        MissionUpload(mission_id="m1", mission={"name": "m", "steps": []}),
        MissionStart(),
        MissionPause(),
        MissionAbort(),
        Land(),
        RecordingSwitch(on=True),
    ]
    assert sorted(b.kind for b in bodies) == sorted(COMMAND_KINDS)
    for i, body in enumerate(bodies):
        cmd = Command(id=f"c{i}", body=body)
        assert parse_station_message(encode(cmd)) == cmd
    with pytest.raises(ProtocolError, match="body"):
        parse_station_message('{"type": "command", "id": "c9", "body": {"kind": "selfdestruct"}}')
    with pytest.raises(ProtocolError, match=r"command\.id"):
        parse_station_message('{"type": "command", "id": "no spaces", "body": {"kind": "land"}}')


def test_hello_ack_and_state():
    hello = Hello(version=1, vehicle_id="sim1", token="t" * 16, profiles=["40hz"])
    assert parse_agent_message(encode(hello)) == hello
    with pytest.raises(ProtocolError, match=r"hello\.token") as exc:
        parse_agent_message(encode(hello).replace("t" * 16, "short"))
    assert "short" not in str(exc.value)  # a token is never echoed
    ack = Ack.failure("c1", "no mission uploaded")
    assert parse_agent_message(encode(ack)) == ack and not ack.ok
    state = VehicleState(t=1.0, mode="POSCTL", armed=True, aiding=Aiding(flow=True))
    assert parse_agent_message(encode(state)) == state
    pose = Pose(t=1.0, position=(1.0, 2.0, -1.0), q_wxyz=(1.0, 0.0, 0.0, 0.0))
    assert parse_agent_message(encode(pose)) == pose
    ev = Event(t=1.0, level="critical", source="failsafe", text="flow lost: holding")
    assert parse_agent_message(encode(ev)) == ev


def test_profile_auto_pin_and_only_pin_names_a_profile():
    ok = Command(id="a1", body=ProfileAuto(mode="on"))
    assert parse_station_message(encode(ok)) == ok
    for body in ('{"kind": "profile_auto", "mode": "pin"}',
                 '{"kind": "profile_auto", "mode": "off", "profile": "40hz"}',
                 '{"kind": "profile_auto", "mode": "maybe"}',
                 '{"kind": "profile_auto", "mode": "pin", "profile": "../x"}'):
        with pytest.raises(ProtocolError, match="profile_auto"):
            parse_station_message(f'{{"type": "command", "id": "a2", "body": {body}}}')
