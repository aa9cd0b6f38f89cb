"""The agent's profile auto mode (onboard_agent.runtime.profile_auto): mission phases and
lookahead on a real mission, the runner on real PX4 telemetry state, and the real agent's
profile_auto command (on / off / pin) through its dispatch table."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

from batmobility.evaluate_profiles import FAST_M_S, segment_mission
from onboard_agent import protocol as proto
from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.flight.telemetry import VehicleState
from onboard_agent.radar.profile import available_profiles, load_profile
from onboard_agent.runtime.agent import Agent
from onboard_agent.runtime.config import AgentConfig, SourcesConfig
from onboard_agent.runtime.pipeline import DownUpdate
from onboard_agent.runtime.profile_auto import AutoProfile, mission_phase, profile_facts
from onboard_agent.runtime.profile_policy import AutoProfileConfig
from onboard_agent.sim.radar.source import open_source

STEPS = mission_from_dict(segment_mission()[0], "segments", 1.84).steps
FACTS = {n: profile_facts(load_profile(n), True) for n in available_profiles()}
IN_AIR = VehicleState(link_up=True, armed=True, landed_state=px4.LANDED_IN_AIR, z=-1.0)


def test_mission_phases_and_the_lookahead_on_the_segment_mission():
    kinds = [s.type for s in STEPS]
    assert kinds[0] == "takeoff" and kinds[-1] == "land"
    assert mission_phase(STEPS, 0, True, 0.0, 6.0)[0] == "takeoff"
    assert mission_phase(STEPS, len(STEPS) - 1, True, 0.0, 6.0)[0] == "landing"
    fast = next(i for i, s in enumerate(STEPS) if getattr(s, "vx", 0) == FAST_M_S)
    # the hover before the fast cruise already asks for its speed (lookahead 6 s > 3 s)
    assert mission_phase(STEPS, fast - 1, True, 0.0, 6.0) == ("hold", FAST_M_S)
    # ... but not with a short lookahead, until the hover is nearly over
    assert mission_phase(STEPS, fast - 1, True, 0.0, 2.0) == ("hold", 0.0)
    assert mission_phase(STEPS, fast - 1, True, 3.0, 2.0) == ("hold", FAST_M_S)
    assert mission_phase(STEPS, fast, True, 0.0, 0.0) == ("cruise", FAST_M_S)
    # a paused cruise holds (its own speed no longer counts)
    assert mission_phase(STEPS, fast, False, 0.0, 0.0) == ("hold", 0.0)


class Recorder:
    """The agent's switch and event ports, recorded."""

    def __init__(self, refuse: bool = False) -> None:
        self.switches: list[tuple[str, str]] = []
        self.events: list[tuple[str, str, str]] = []
        self.refuse = refuse

    def switch(self, name: str, reason: str) -> None:
        if self.refuse:
            raise UserError(f"profile {name}: no usable flow model")
        self.switches.append((name, reason))

    def event(self, level: str, source: str, text: str) -> None:
        self.events.append((level, source, text))


PREFER = ["30hz", "40hz", "50hz", "15hz"]
"""A preference that is not the default's (30 Hz first), so a hold at 40 Hz switches."""


def runner(rec: Recorder, enabled: bool = True, start: str = "40hz") -> AutoProfile:
    cfg = AutoProfileConfig(enabled=enabled, dwell_s=5.0, prefer_hold=PREFER,
                            prefer_cruise=PREFER, prefer_approach=PREFER)
    return AutoProfile(cfg, start, FACTS, rec.switch, rec.event)


def test_runner_switches_in_the_air_with_the_reason_as_an_event():
    rec = Recorder()
    auto = runner(rec)
    counters = {"down_updates": 0, "down_valid": 0, "down_late": 0}
    assert auto.tick(100.0, counters, IN_AIR, None, None) == "30hz"  # hold preference
    assert rec.switches[0][0] == "30hz" and "hold at 0.00 m/s" in rec.switches[0][1]
    level, source, text = rec.events[-1]
    assert (level, source) == ("info", "profile")
    assert text.startswith("auto 40hz -> 30hz: hold at 0.00 m/s, 1.00 m: 30hz is preferred")
    assert auto.reason == rec.switches[0][1]
    # cruising at 1.7 m/s: 30 Hz aliases, but the dwell holds the switch back ...
    fast = VehicleState(link_up=True, armed=True, landed_state=px4.LANDED_IN_AIR, z=-1.0,
                        vx=1.7)
    assert auto.tick(102.0, counters, fast, None, None) is None
    # ... until it has passed
    assert auto.tick(105.5, counters, fast, None, None) == "40hz"
    assert "30hz v_max 1.62 m/s does not fit" in rec.switches[-1][1]


def test_runner_never_switches_on_the_ground_in_take_off_or_landing_or_manual():
    rec = Recorder()
    auto = runner(rec)
    counters = {"down_updates": 0}
    for landed in (px4.LANDED_ON_GROUND, px4.LANDED_TAKEOFF, px4.LANDED_LANDING,
                   px4.LANDED_UNDEFINED):
        tel = VehicleState(link_up=True, landed_state=landed, vx=1.7)
        assert auto.tick(100.0, counters, tel, None, None) is None
    assert runner(rec, enabled=False).tick(100.0, counters, IN_AIR, None, None) is None
    assert rec.switches == []


def test_a_refused_switch_keeps_the_profile_and_avoids_the_refused_one():
    rec = Recorder(refuse=True)
    auto = runner(rec)
    assert auto.tick(100.0, {}, IN_AIR, None, None) is None
    assert auto.state.current == "40hz"
    assert auto.state.degraded_until["30hz"] > 100.0
    assert rec.events[-1][0] == "warning" and "kept 40hz" in rec.events[-1][2]


def test_poor_valid_fraction_on_real_counters_degrades():
    rec = Recorder()
    auto = runner(rec, start="30hz")
    # 30hz is the hold preference; 50 updates in the window, 10 valid
    auto.tick(100.0, {"down_updates": 0, "down_valid": 0, "down_late": 0}, IN_AIR, None, None)
    got = auto.tick(101.0, {"down_updates": 50, "down_valid": 10, "down_late": 0}, IN_AIR,
                    None, None)
    assert got is not None and got != "30hz"
    assert "30hz degraded: only 20 % of its updates valid" in rec.switches[-1][1]


def _update(source: str) -> DownUpdate:
    """A valid update at 1.0 m/s whose heatmap baseline reads 0.2 m/s."""
    return DownUpdate(frame=1, t=0.0, vx=1.0, vy=0.0, flow_x=1.0, flow_y=0.0, altitude=1.0,
                      quality=200, valid=True, reason="", heatmap=None, baseline=(0.2, 0.0),
                      source=source)


def test_the_baseline_rule_judges_the_learned_model_not_the_ego_motion():
    """The physics baseline checks a learned velocity; an ego-motion velocity is the better
    physics estimate of the two (at 1 m/s the baseline reading 0.2 m/s degraded 50 Hz in the
    lockstep segment missions for nothing)."""
    for source, degraded in (("ego-motion", False), ("model", True)):
        rec = Recorder()
        auto = runner(rec, start="30hz")  # the preference: no switch unless degraded
        c0 = {"down_updates": 0, "down_valid": 0, "down_late": 0}
        auto.tick(100.0, c0, IN_AIR, None, _update(source))
        c1 = {"down_updates": 50, "down_valid": 50, "down_late": 0}
        got = auto.tick(101.0, c1, IN_AIR, None, _update(source))
        assert (got is not None) == degraded, source
        if degraded:
            assert "flow disagrees with the physics baseline by 0.80 m/s" in rec.switches[-1][1]


def test_the_quality_rules_judge_the_flight_not_the_take_off():
    """Regression (2026-12-25): the window kept the climb's updates, and in the first hold
    after a take-off on wood their baseline disagreement (0.33 m/s median) degraded 15 Hz
    for 30 s. Samples outside the flying phases leave the window."""
    rec = Recorder()
    auto = runner(rec, start="30hz")  # the preference: no switch unless degraded
    climbing = VehicleState(link_up=True, armed=True, landed_state=px4.LANDED_TAKEOFF, z=-0.5)
    c = {"down_updates": 0, "down_valid": 0, "down_late": 0}
    for k, t in enumerate((100.0, 100.5, 101.0)):
        c = {"down_updates": 20 * k, "down_valid": 20 * k, "down_late": 0}
        assert auto.tick(t, c, climbing, None, _update("model")) is None
    agreeing = DownUpdate(frame=2, t=0.0, vx=1.0, vy=0.0, flow_x=1.0, flow_y=0.0,
                          altitude=1.0, quality=200, valid=True, reason="", heatmap=None,
                          baseline=(1.0, 0.0), source="model")
    for k, t in enumerate((101.5, 102.0, 102.5), start=3):
        c = {"down_updates": 20 * k, "down_valid": 20 * k, "down_late": 0}
        assert auto.tick(t, c, IN_AIR, None, agreeing) is None, rec.switches
    assert rec.switches == []


def test_the_real_agent_takes_profile_auto_commands(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as px4_port:
        px4_port.bind(("127.0.0.1", 0))
        cfg = AgentConfig(
            vehicle_id="auto", profile="40hz", preload_profiles=["30hz", "40hz"],
            sources=SourcesConfig(down="sim://carpet?realtime=1"),
            mavlink={"connection": f"udpout:127.0.0.1:{px4_port.getsockname()[1]}"},  # type: ignore[arg-type]
            recording={"dir": tmp_path / "rec"},  # type: ignore[arg-type]
            profile_auto={"period_s": 0.1},  # type: ignore[arg-type]
        )
        agent = Agent(cfg, open_url=open_source).start(wait_px4_s=0.1)
        try:
            def command(body: object) -> proto.Ack:
                return agent.handle_command(proto.Command(id="c1", body=body))  # type: ignore[arg-type]

            assert not agent.auto.facts["15hz"].model_ok  # not preloaded: never picked
            ack = command(proto.ProfileAuto(mode="on"))
            assert ack.ok and ack.detail == {"mode": "auto", "profile": "40hz",
                                             "reason": "operator turned auto on"}
            assert agent.vehicle_state().profile_mode == "auto"
            # on the ground (no PX4 says otherwise): the hold preference (30hz) must wait
            time.sleep(1.0)
            assert agent.profile.name == "40hz" and agent.counters.values["switches"] == 0
            # manual switches are refused while auto is on, with the reason
            ack = command(proto.ProfileSwitch(profile="30hz"))
            assert not ack.ok and "profile auto is on" in str(ack.reason)
            # the mission speed limit is the fastest candidate's v_max in auto
            assert math.isclose(agent._speed_cap(), min(
                agent.config.limits.max_horizontal_m_s, FACTS["40hz"].v_max_m_s))
            ack = command(proto.ProfileAuto(mode="pin", profile="30hz"))
            assert ack.ok and ack.detail is not None and ack.detail["mode"] == "manual"
            assert agent.profile.name == "30hz" and agent.auto.state.current == "30hz"
            assert any(e.text == "profile mode manual: operator pinned 30hz"
                       for e in agent.events)
            ack = command(proto.ProfileAuto(mode="pin", profile="15hz"))  # not preloaded
            assert ack.ok and agent.profile.name == "15hz"  # pinning loads it on demand
        finally:
            agent.stop()
