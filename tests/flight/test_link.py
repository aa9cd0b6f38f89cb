"""The MAVLink link and the simulated PX4 talking over real UDP on 127.0.0.1."""

from __future__ import annotations

import math
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.flight import px4
from onboard_agent.flight.clock import ScaledClock, WallClock
from onboard_agent.flight.flow import FlowSender
from onboard_agent.flight.link import CommandFailed, LinkConfig, MavLink
from onboard_agent.flight.offboard import Offboard, Setpoint
from onboard_agent.flight.telemetry import Telemetry
from onboard_agent.sim.px4.vehicle import SimVehicle


def test_our_heartbeat_bytes_on_the_wire(clock: ScaledClock) -> None:
    """A raw UDP peer (standing in for PX4) decodes what the link sends."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    lk = MavLink(LinkConfig(connection=f"udpout:127.0.0.1:{peer.getsockname()[1]}",
                            source_system=1, source_component=191), clock).start()
    try:
        data, _ = peer.recvfrom(4096)
    finally:
        lk.close()
        peer.close()
    assert data[0] == 0xFD  # MAVLink 2
    (hb,) = mavlink2.MAVLink(None).parse_buffer(data)
    assert hb.get_type() == "HEARTBEAT"
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
    assert (hb.type, hb.autopilot, hb.base_mode, hb.system_status) == (18, 8, 0, 4)


def test_telemetry_decodes_px4_heartbeat_and_streams(link: tuple[MavLink, Telemetry]) -> None:
    lk, tel = link
    assert lk.target_system == 1 and lk.target_component == 1
    assert tel.wait_for(lambda s: s.t_position > -math.inf and s.landed_state == 1, 3.0)
    s = tel.state
    assert s.link_up and not s.armed
    assert (s.main_mode, s.mode_name) == (px4.MAIN_POSCTL, "POSCTL")
    assert s.asdict()["landed_state_name"] == "ON_GROUND"


def test_command_results_are_surfaced(link: tuple[MavLink, Telemetry]) -> None:
    lk, _ = link
    assert lk.set_message_interval(230, 5.0).accepted
    bad = lk.command(px4.CMD_SET_MESSAGE_INTERVAL, (0, 1000))
    assert bad.result_name == "FAILED"
    unknown = lk.command(31000)
    assert unknown.result_name == "UNSUPPORTED" and unknown.attempts == 1
    with pytest.raises(CommandFailed, match=r"MAV_CMD 31000\) -> UNSUPPORTED"):
        lk.command(31000, what="thing", check=True)


def test_no_ack_is_retried_then_reported(clock: ScaledClock) -> None:
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    silent.settimeout(2.0)
    lk = MavLink(LinkConfig(connection=f"udpout:127.0.0.1:{silent.getsockname()[1]}",
                            command_timeout_s=0.2, command_retries=3), clock).start()
    try:
        assert lk.command(px4.CMD_COMPONENT_ARM_DISARM, (1, 0)).attempts == 0  # PX4 not heard
        _, addr = silent.recvfrom(4096)  # our heartbeat tells the fake PX4 where we are
        fake = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        silent.sendto(fake.heartbeat_encode(2, 12, 1, 0, 3).pack(fake), addr)
        assert lk.wait_up(2.0)
        res = lk.command(px4.CMD_COMPONENT_ARM_DISARM, (1, 0))
    finally:
        lk.close()
    silent.settimeout(0.5)
    commands = 0
    try:
        while True:
            for m in mavlink2.MAVLink(None).parse_buffer(silent.recvfrom(4096)[0]) or []:
                if m.get_type() == "COMMAND_LONG":
                    commands += 1
                    assert m.confirmation == commands - 1
    except TimeoutError:
        pass
    silent.close()
    assert res.result_name == "NO_ACK" and res.attempts == 3 and commands == 3


def test_arming_denied_without_flow_then_allowed(
    link: tuple[MavLink, Telemetry], vehicle: SimVehicle
) -> None:
    lk, tel = link
    ob = Offboard(lk, tel)
    with pytest.raises(CommandFailed, match="TEMPORARILY_REJECTED"):
        ob.arm()
    assert any("Arming denied" in t for t in vehicle.statustexts)
    assert tel.wait_for(lambda s: any("Arming denied" in t for t in s.statustext), 2.0)
    # flow (quality 0 on the ground is enough) makes the estimate valid; OFFBOARD needs the
    # setpoint stream; then arming succeeds and is confirmed by the heartbeat
    flow = FlowSender(lk, 40.0).start_keepalive()
    try:
        assert tel.wait_for(lambda s: s.velocity_valid, 5.0)
        ob.enter_offboard()
        assert tel.state.mode_name == "OFFBOARD"
        ob.arm()
        assert tel.state.armed and vehicle.armed
        ob.disarm()
        assert not vehicle.armed
    finally:
        ob.stop_stream()
        flow.stop()


def test_offboard_mode_rejected_when_armed_without_stream(
    link: tuple[MavLink, Telemetry], vehicle: SimVehicle
) -> None:
    lk, tel = link
    ob = Offboard(lk, tel)
    flow = FlowSender(lk, 40.0).start_keepalive()
    try:
        assert tel.wait_for(lambda s: s.velocity_valid, 5.0)
        ob.enter_offboard()
        ob.arm()
        ob.stop_stream()
        lk.clock.sleep(1.5)  # > COM_OF_LOSS_T
        res = lk.command(px4.CMD_DO_SET_MODE, (1, px4.MAIN_OFFBOARD, 0))
        assert res.result_name == "TEMPORARILY_REJECTED"
        assert any("no offboard signal" in t for t in vehicle.statustexts)
        assert lk.command(px4.CMD_DO_SET_MODE, (1, px4.MAIN_AUTO, px4.AUTO_LAND)).accepted
        assert tel.wait_for(lambda s: s.mode_name == "AUTO.LAND", 2.0)
    finally:
        flow.stop()


def test_invalid_setpoint_is_rejected_and_nothing_sent(link: tuple[MavLink, Telemetry]) -> None:
    lk, tel = link
    ob = Offboard(lk, tel)
    ob.set(Setpoint(vx=0.3))
    for bad, field in [(Setpoint(vx=math.nan), "setpoint.vx"),
                       (Setpoint(vz=math.inf), "setpoint.vz"),
                       (Setpoint(vx=5.0), "horizontal speed 5 m/s exceeds the limit 2 m/s"),
                       (Setpoint(yaw_rate=3.0), "setpoint.yaw_rate")]:
        with pytest.raises(Exception, match=field.replace(".", r"\.")):
            ob.set(bad)
        assert ob.setpoint == Setpoint(vx=0.3)
    ob.start_stream()
    lk.clock.sleep(0.5)
    ob.stop_stream()
    assert ob.sent >= 5 and ob.last_sent == Setpoint(vx=0.3)


def test_link_goes_down_when_px4_stops(clock: ScaledClock, vehicle: SimVehicle) -> None:
    lk = MavLink(LinkConfig(connection=f"udpout:127.0.0.1:{vehicle.port}", px4_timeout_s=2.0),
                 clock)
    tel = Telemetry(lk)
    changes: list[bool] = []
    lk.on_link_change(changes.append)
    lk.start()
    try:
        assert lk.wait_up(3.0)
        vehicle.mute = True
        assert tel.wait_for(lambda s: not s.link_up, 4.0)
        assert changes == [True, False] and not lk.up
    finally:
        lk.close()


def test_serial_connection_over_a_pty() -> None:
    """A serial link (pyserial on a pseudo-terminal) carries the same MAVLink 2 bytes."""
    import os
    import select

    master, slave = os.openpty()
    lk = MavLink(LinkConfig(connection=os.ttyname(slave), baud=921600), WallClock())
    tel = Telemetry(lk)
    lk.start()
    px4_side = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    got = b""
    try:
        for _ in range(30):
            hb = px4_side.heartbeat_encode(2, 12, 129, px4.OFFBOARD.custom_mode, 4)
            os.write(master, hb.pack(px4_side))
            if select.select([master], [], [], 0.1)[0]:
                got += os.read(master, 4096)
            if lk.up and got:
                break
        assert tel.wait_for(lambda s: s.armed and s.mode_name == "OFFBOARD", 1.0)
    finally:
        lk.close()
        os.close(master)
        os.close(slave)
    msgs = mavlink2.MAVLink(None).parse_buffer(got) or []
    assert got[0] == 0xFD and msgs[0].get_type() == "HEARTBEAT" and msgs[0].type == 18


def test_rates_are_requested_again_after_px4_comes_back(
    clock: ScaledClock, vehicle: SimVehicle
) -> None:
    from onboard_agent.flight.stack import TELEMETRY_RATES_HZ, FlightStack

    stack = FlightStack(LinkConfig(connection=f"udpout:127.0.0.1:{vehicle.port}",
                                   px4_timeout_s=1.0), 40.0, clock)
    stack.start(5.0)
    try:
        assert set(stack.rate_results) == set(TELEMETRY_RATES_HZ)
        assert all(r.accepted for r in stack.rate_results.values())
        assert vehicle.stream_rates[230] == 5.0  # ESTIMATOR_STATUS raised from PX4's 1 Hz
        vehicle.mute = True
        assert stack.telemetry.wait_for(lambda s: not s.link_up, 3.0)
        vehicle.reset_streams()  # as after a PX4 reboot
        assert vehicle.stream_rates[230] == 1.0
        vehicle.mute = False
        assert stack.telemetry.wait_for(lambda s: s.link_up, 3.0)
        clock.sleep(1.0)
        assert vehicle.stream_rates[230] == 5.0
        s = stack.telemetry.state
        assert 14.0 < s.battery_voltage_v <= 16.8 and 0 <= s.battery_remaining_pct <= 100
        assert s.estimator_flags & px4.EST_ATTITUDE
    finally:
        stack.close()


def test_the_range_goes_out_its_hold_after_the_flow() -> None:
    """A raw UDP peer sees each DISTANCE_SENSOR ``range_hold_s`` after its OPTICAL_FLOW_RAD
    (the hold that gives every profile one EKF2_RNG_DELAY), and at once without a hold."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    clock = WallClock()
    lk = MavLink(LinkConfig(connection=f"udpout:127.0.0.1:{peer.getsockname()[1]}"),
                 clock).start()
    flow = FlowSender(lk, 40.0).start_keepalive()
    parser = mavlink2.MAVLink(None)

    def arrivals(n: int) -> list[tuple[str, float]]:
        out: list[tuple[str, float]] = []
        while len(out) < n:
            data, _ = peer.recvfrom(4096)
            at = clock.now()
            out += [(m.get_type(), at) for m in parser.parse_buffer(data) or []
                    if m.get_type() in ("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR")]
        return out

    try:
        for hold in (0.0, 0.05):
            flow.range_hold_s = hold
            flow.send(int(clock.now() * 1e6), 0.3, 0.0, 1.0, 200, 25_000)
            (kind_a, t_a), (kind_b, t_b) = arrivals(2)
            assert (kind_a, kind_b) == ("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR")
            assert hold <= t_b - t_a < hold + 0.03
    finally:
        flow.stop()
        lk.close()
        peer.close()
