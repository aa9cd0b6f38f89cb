"""PX4 parameters: bytewise int encoding, `batmobility px4 params --apply` and the position
hold's gains read from PX4, over UDP."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from batmobility.cli import app
from onboard_agent.flight.clock import WallClock
from onboard_agent.flight.executor import HoldTuning
from onboard_agent.flight.link import LinkConfig
from onboard_agent.flight.mission import Mission
from onboard_agent.flight.params import (
    PARAM_INT32,
    PARAM_REAL32,
    decode_param,
    encode_param,
    recommended_for_profile,
    recommended_params,
    setup_problems,
)
from onboard_agent.flight.stack import FlightStack
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.px4.params import PX4_DEFAULTS
from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig


def test_int_params_travel_bytewise() -> None:
    wire = encode_param(1, PARAM_INT32)
    assert struct.pack("<f", wire) == struct.pack("<i", 1)  # not 1.0 (= 1065353216 as int)
    assert wire != 1.0 and decode_param(wire, PARAM_INT32) == 1
    assert encode_param(0.7, PARAM_REAL32) == struct.unpack("<f", struct.pack("<f", 0.7))[0]


@given(st.integers(-(2**22), 2**31 - 2**23 - 1))
def test_int_round_trip(v: int) -> None:
    # (ints whose bits form a signalling NaN, e.g. -4194305, cannot survive a float32 field)
    assert decode_param(encode_param(v, PARAM_INT32), PARAM_INT32) == v
    assert decode_param(encode_param(-1, PARAM_INT32), PARAM_INT32) == -1


def test_recommended_values_follow_the_radar_limits() -> None:
    p = {x.name: x for x in recommended_params(0.15, 8.0, 6.0, 5.0, 17.2)}
    assert p["SENS_FLOW_MINHGT"].value == 0.15 and p["SENS_FLOW_MAXHGT"].value == 8.0
    assert p["SENS_FLOW_MAXR"].value == 6.0 and p["EKF2_OF_DELAY"].value == 5
    assert p["EKF2_RNG_DELAY"].value == 17 and "EKF2_MAG_DECL" not in p
    assert p["EKF2_GPS_CTRL"].value == 0 and p["COM_OBL_RC_ACT"].value == 4
    assert p["SYS_HAS_GPS"].reboot and not p["EKF2_OF_CTRL"].reboot


def test_cli_prints_and_applies_params_to_the_simulated_px4() -> None:
    runner = CliRunner()
    out = runner.invoke(app, ["px4", "params"])
    assert out.exit_code == 0 and "EKF2_OF_CTRL" in out.output and "COM_OBL_RC_ACT" in out.output
    rows = [line.split()[:2] for line in out.output.splitlines()]
    assert "--mag-decl-deg" in out.output and "EKF2_MAG_DECL" not in [r[0] for r in rows[1:]]
    with_decl = runner.invoke(app, ["px4", "params", "--mag-decl-deg", "3.4"])
    assert with_decl.exit_code == 0
    assert ["EKF2_MAG_DECL", "3.4"] in [line.split()[:2] for line in with_decl.output.splitlines()]
    bad = runner.invoke(app, ["px4", "params", "--mag-decl-deg", "nan"])
    assert bad.exit_code != 0 and "declination" in str(bad.exception)
    v = SimVehicle(SimVehicleConfig(listen_port=0), WallClock()).start()
    try:
        assert v.param("EKF2_GPS_CTRL") == 7 and v.param("SENS_FLOW_MAXR") == 8.0
        res = runner.invoke(app, ["px4", "params", "--apply", f"udpout:127.0.0.1:{v.port}"])
        assert res.exit_code == 0, res.output
        assert "set EKF2_GPS_CTRL" in res.output and "reboot" in res.output
        assert v.param("EKF2_GPS_CTRL") == 0 and v.param("COM_OBL_RC_ACT") == 4
        assert v.param("SENS_FLOW_MAXR") == 8.0
        assert v.param("SENS_FLOW_MINHGT") == pytest.approx(0.1)  # float32 on the wire
        assert v.param("EKF2_OF_DELAY") == 5  # the latency after the last chirp
        assert v.param("EKF2_RNG_DELAY") == 38  # + half the 15 Hz frame's 66 ms, for every profile
        # saved to PX4's storage, so a reboot right after keeps them (a SITL check once
        # flew on defaults: PX4 was shut down before its autosave ran)
        assert "saved" in res.output
        assert v.stored_params["EKF2_OF_N_MIN"][0] == pytest.approx(0.05)
        assert v.stored_params["EKF2_GPS_CTRL"][0] == 0
    finally:
        v.close()


def test_cli_px4_sim_runs_and_rejects_bad_ports() -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["px4", "sim", "--port", "0", "--duration-s", "1.2"])
    assert res.exit_code == 0, res.output
    assert "simulated PX4 on udp 127.0.0.1:" in res.output
    assert "POSCTL" in res.output and "disarmed" in res.output
    bad = runner.invoke(app, ["px4", "sim", "--port", "70000"])
    assert bad.exit_code != 0
    assert "listen_port" in str(bad.exception) and "70000" in str(bad.exception)


@pytest.mark.parametrize(("vel_p", "expected_tau"), [(3.0, 1 / 3.0), (9.0, 1 / 1.8)])
def test_the_position_hold_takes_its_gains_from_px4(vel_p: float, expected_tau: float) -> None:
    """A stop holds where the vehicle comes to rest: about v / MPC_XY_VEL_P_ACC ahead on the
    vehicle's own tuning (a stiffer PX4 stops sooner; PX4's default projected 9 cm too far
    at 0.4 m/s and MPC_XY_VEL_P_ACC 3). A value outside PX4's range keeps the default."""
    v = SimVehicle(SimVehicleConfig(listen_port=0), WallClock(),
                   params={"MPC_XY_P": 0.6, "MPC_XY_VEL_P_ACC": vel_p}).start()
    stack = FlightStack(LinkConfig(connection=f"udpout:127.0.0.1:{v.port}"), 40.0)
    try:
        stack.start(wait_link_s=5.0)
        assert stack.tuning.position_gain == pytest.approx(0.6)  # float32 on the wire
        assert stack.tuning.brake_tau_s == pytest.approx(expected_tau)
        ex = stack.executor(_hover_mission())
        assert ex.tuning == stack.tuning
        # a later link-up (a PX4 reboot) re-reads the gains: a running mission uses them
        stack.tuning = HoldTuning(0.5, 0.4)
        assert ex.tuning == HoldTuning(0.5, 0.4)
    finally:
        stack.close()
        v.close()


def _hover_mission() -> Mission:
    return Mission.model_validate({"name": "h", "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, {"type": "hover", "duration_s": 1},
        {"type": "land"}]})


def test_the_hold_assumes_the_defaults_the_simulated_px4_has() -> None:
    """Two homes of PX4's hold gains: the agent's assumption when PX4 does not answer
    (HoldTuning) and the simulated PX4's parameter table; they must stay PX4's defaults."""
    assumed = HoldTuning()
    assert assumed.position_gain == pytest.approx(PX4_DEFAULTS["MPC_XY_P"][0])
    assert assumed.brake_tau_s == pytest.approx(1 / PX4_DEFAULTS["MPC_XY_VEL_P_ACC"][0])


def test_setup_problems_name_a_px4_set_up_for_the_old_timing_and_clear_after_apply() -> None:
    """PX4's defaults (EKF2_OF_DELAY 20, EKF2_RNG_DELAY 5, EKF2_MAG_DECL 0) and the one-frame
    delay `px4 params` wrote before 2026-12-24 are all reported; the recommendations are not."""
    prof = load_profile("40hz")
    v = SimVehicle(SimVehicleConfig(listen_port=0), WallClock(),
                   params={"EKF2_OF_DELAY": 25.0}).start()
    stack = FlightStack(LinkConfig(connection=f"udpout:127.0.0.1:{v.port}"), 40.0)
    try:
        stack.start(wait_link_s=5.0)
        found = setup_problems(stack.params, prof)
        assert len(found) == 3
        assert found[0].startswith("EKF2_OF_DELAY is 25 ms, the agent's timing needs 5 ms")
        assert "places every sample 20 ms before its time" in found[0]
        assert found[1].startswith("EKF2_RNG_DELAY is 5 ms, the agent's timing needs 38 ms")
        assert "33 ms after its time" in found[1]
        assert "EKF2_MAG_DECL is 0" in found[2] and "--mag-decl-deg" in found[2]
        for prm in recommended_for_profile(prof, mag_decl_deg=3.4):
            stack.params.set(prm)
        assert setup_problems(stack.params, prof) == []
        # one setup fits every shipped profile (the agent holds the range back, so a
        # switch in flight keeps EKF2_RNG_DELAY right; it was 17 ms here and 38 at 15 Hz)
        for name in ("15hz", "30hz", "50hz"):
            assert setup_problems(stack.params, load_profile(name)) == []
    finally:
        stack.close()
        v.close()
