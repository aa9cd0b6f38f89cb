"""The adaptive profile policy (onboard_agent.runtime.profile_policy): properties over random
flights, and the rules one by one on the shipped profiles' real limits."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from onboard_agent.radar.profile import available_profiles, load_profile
from onboard_agent.runtime.profile_auto import profile_facts
from onboard_agent.runtime.profile_policy import (
    FLYING_PHASES,
    AutoProfileConfig,
    Phase,
    PolicyState,
    ProfileFacts,
    Situation,
    choose,
)

CFG = AutoProfileConfig()
SHIPPED = {n: profile_facts(load_profile(n), True) for n in available_profiles()}
PHASES: list[Phase] = ["ground", "takeoff", "landing", "hold", "cruise", "approach"]


def situation(t: float, phase: str = "hold", speed: float = 0.0, alt: float = 1.0,
              **kw: float) -> Situation:
    return Situation(t_s=t, phase=phase, commanded_speed_m_s=speed,  # type: ignore[arg-type]
                     estimated_speed_m_s=speed, altitude_m=alt, **kw)  # type: ignore[arg-type]


def test_shipped_limits_are_what_the_policy_reads():
    # the paper's Table 1 rows as the policy sees them: 15/30 Hz alias above 1.62 m/s
    assert SHIPPED["15hz"].v_max_m_s == pytest.approx(1.62, abs=0.01)
    assert SHIPPED["30hz"].v_max_m_s == pytest.approx(1.62, abs=0.01)
    assert SHIPPED["40hz"].v_max_m_s == pytest.approx(1.84, abs=0.01)
    assert SHIPPED["50hz"].v_max_m_s == pytest.approx(1.84, abs=0.01)
    assert all(f.max_altitude_m > 4.0 and f.min_altitude_m < 0.3 for f in SHIPPED.values())


def test_fast_cruise_leaves_a_profile_whose_v_max_does_not_fit():
    state = PolicyState("30hz")
    c = choose(situation(10.0, "cruise", 1.7), SHIPPED, state, CFG)
    assert c is not None and c.profile in ("40hz", "50hz")
    assert "30hz v_max 1.62 m/s does not fit" in c.reason
    assert state.current == c.profile and state.last_switch_t == 10.0


def test_a_speed_beyond_every_profile_takes_the_largest_v_max():
    """Regression (2026-12-25): at 1.8 m/s commanded (within the 40 / 50 Hz v_max of 1.84
    m/s, beyond their 95 % fit) no candidate fitted, and auto stayed on 15 Hz through the
    step, its doppler aliasing at 1.7 m/s true. The closest to fitting is taken, and kept."""
    state = PolicyState("15hz")
    c = choose(situation(10.0, "cruise", 1.8), SHIPPED, state, CFG)
    assert c is not None and c.profile in ("40hz", "50hz")
    assert "no candidate fits 95 % of its v_max" in c.reason
    assert choose(situation(20.0, "cruise", 1.8), SHIPPED, state, CFG) is None
    # a tie in v_max keeps the current profile
    assert choose(situation(10.0, "cruise", 1.8), SHIPPED, PolicyState("50hz"), CFG) is None


def test_no_switch_to_a_profile_that_cannot_fly_a_step_within_the_dwell():
    """Regression (2026-12-25): with 15 Hz preferred in a hold, the policy left 50 Hz in the
    hover 3.3 s before a 1.7 m/s step (beyond the 3 s lookahead), and the 5 s dwell then kept
    it on 15 Hz through that step. A new profile must fit the steps of the coming dwell."""
    cfg = AutoProfileConfig(prefer_hold=["15hz", "30hz", "50hz", "40hz"])
    state = PolicyState("50hz")
    coming = situation(10.0, "hold", committed_speed_m_s=1.7)
    assert choose(coming, SHIPPED, state, cfg) is None
    c = choose(situation(10.0, "hold", committed_speed_m_s=0.4), SHIPPED, state, cfg)
    assert c is not None and c.profile == "15hz"
    # the current profile itself is judged on the lookahead alone: 15 Hz stays in a hold
    # whose next fast step lies beyond the lookahead (the switch comes when it is within)
    assert choose(situation(20.0, "hold", committed_speed_m_s=1.7), SHIPPED, state, cfg) is None


def test_hold_goes_to_the_hold_preference_and_stays():
    state = PolicyState(CFG.prefer_hold[-1])
    c = choose(situation(10.0, "hold"), SHIPPED, state, CFG)
    assert c is not None and c.profile == CFG.prefer_hold[0]
    assert "preferred for hold" in c.reason
    assert choose(situation(100.0, "hold"), SHIPPED, state, CFG) is None


def test_no_switch_in_take_off_landing_or_on_the_ground():
    for phase in ("ground", "takeoff", "landing"):
        state = PolicyState("15hz")  # does not fit 1.7 m/s: would switch if it could
        assert choose(situation(10.0, phase, 1.7), SHIPPED, state, CFG) is None
        assert state.current == "15hz"


def test_missing_model_is_never_picked():
    facts = dict(SHIPPED)
    facts["40hz"] = ProfileFacts(**{**facts["40hz"].__dict__, "model_ok": False})
    c = choose(situation(10.0, "cruise", 1.7), facts, PolicyState("30hz"), CFG)
    assert c is not None and c.profile == "50hz"
    facts["50hz"] = ProfileFacts(**{**facts["50hz"].__dict__, "model_ok": False})
    assert choose(situation(10.0, "cruise", 1.7), facts, PolicyState("30hz"), CFG) is None


def test_altitude_outside_the_range_limits_does_not_fit():
    facts = dict(SHIPPED)
    facts["30hz"] = ProfileFacts(**{**facts["30hz"].__dict__, "max_altitude_m": 1.5})
    c = choose(situation(10.0, "hold", 0.0, alt=2.0), facts, PolicyState("30hz"), CFG)
    assert c is not None and c.profile != "30hz" and "range" in c.reason


def test_poor_flow_degrades_the_current_profile_for_a_while():
    first = CFG.prefer_hold[0]
    state = PolicyState(first)
    bad = situation(10.0, "hold", updates=40, valid_fraction=0.3, late_fraction=0.0)
    c = choose(bad, SHIPPED, state, CFG)
    assert c is not None and c.profile != first and f"{first} degraded: only 30 %" in c.reason
    # back to the preferred one only after degraded_s
    ok = dict(updates=40, valid_fraction=1.0, late_fraction=0.0)
    assert choose(situation(10.0 + CFG.dwell_s + 1, "hold", **ok), SHIPPED, state,
                  CFG) is None
    c = choose(situation(10.0 + CFG.degraded_s + 1, "hold", **ok), SHIPPED, state, CFG)
    assert c is not None and c.profile == first


def test_late_updates_and_baseline_disagreement_degrade():
    late = situation(10.0, "hold", updates=40, valid_fraction=1.0, late_fraction=0.5)
    c = choose(late, SHIPPED, PolicyState("30hz"), CFG)
    assert c is not None and "late" in c.reason
    off = situation(10.0, "hold", updates=40, valid_fraction=1.0, late_fraction=0.0,
                    baseline_error_m_s=0.8)
    c = choose(off, SHIPPED, PolicyState("30hz"), CFG)
    assert c is not None and "physics baseline" in c.reason


def test_a_preference_waits_for_the_speed_to_settle_a_limit_does_not():
    # braking out of a fast cruise into a hover: 15hz is preferred but the vehicle still
    # moves at 1.4 m/s (commanded 0): wait
    braking = Situation(t_s=10.0, phase="hold", commanded_speed_m_s=0.0,
                        estimated_speed_m_s=1.4, altitude_m=1.0, step_speed_m_s=0.0)
    assert choose(braking, SHIPPED, PolicyState("40hz"), CFG) is None
    settled = Situation(t_s=10.0, phase="hold", commanded_speed_m_s=0.0,
                        estimated_speed_m_s=0.1, altitude_m=1.0, step_speed_m_s=0.0)
    c = choose(settled, SHIPPED, PolicyState("40hz"), CFG)
    assert c is not None and c.profile == CFG.prefer_hold[0] == "15hz"
    # accelerating into a fast cruise on a profile that does not fit: switch at once, to the
    # first of the cruise preference that fits
    fast = Situation(t_s=10.0, phase="cruise", commanded_speed_m_s=1.7,
                     estimated_speed_m_s=0.2, altitude_m=1.0, step_speed_m_s=1.7)
    c = choose(fast, SHIPPED, PolicyState("30hz"), CFG)
    assert c is not None and c.profile == "40hz"


def test_speed_hysteresis_keeps_the_current_profile_near_its_limit():
    # 1.55 m/s: above speed_fit x 1.62 (1.54), below speed_exit x 1.62 (1.62)
    cfg = AutoProfileConfig(prefer_cruise=["30hz", "40hz", "50hz", "15hz"])
    assert choose(situation(10.0, "cruise", 1.55), SHIPPED, PolicyState("30hz"), cfg) is None
    c = choose(situation(10.0, "cruise", 1.55), SHIPPED, PolicyState("15hz"), cfg)
    assert c is not None and c.profile == "40hz"  # 30hz does not fit on entry


def test_config_limits_are_checked():
    with pytest.raises(ValidationError, match="hysteresis"):
        AutoProfileConfig(speed_fit=0.9, speed_exit=0.8)
    with pytest.raises(ValidationError, match="not among candidates"):
        AutoProfileConfig(candidates=["40hz"], prefer_hold=["30hz"])
    with pytest.raises(ValidationError, match="dwell_s"):
        AutoProfileConfig(dwell_s=0.5)
    with pytest.raises(ValidationError, match="99hz not shipped profiles"):
        AutoProfileConfig(candidates=["99hz", "40hz"], prefer_hold=["40hz"],
                          prefer_cruise=["40hz"], prefer_approach=["40hz"])


@st.composite
def flights(draw: st.DrawFn) -> list[Situation]:
    """A random sequence of situations at random intervals."""
    n = draw(st.integers(5, 40))
    t = 0.0
    out = []
    for _ in range(n):
        t += draw(st.floats(0.1, 3.0))
        updates = draw(st.integers(0, 200))
        out.append(Situation(
            t_s=t, phase=draw(st.sampled_from(PHASES)),
            commanded_speed_m_s=draw(st.floats(0.0, 2.5)),
            estimated_speed_m_s=draw(st.floats(0.0, 2.5)),
            altitude_m=draw(st.one_of(st.just(math.nan), st.floats(0.0, 6.0))),
            step_speed_m_s=draw(st.one_of(st.just(math.nan), st.floats(0.0, 2.5))),
            committed_speed_m_s=draw(st.one_of(st.just(math.nan), st.floats(0.0, 2.5))),
            updates=updates, valid_fraction=draw(st.floats(0.0, 1.0)),
            late_fraction=draw(st.floats(0.0, 1.0)),
            baseline_error_m_s=draw(st.floats(0.0, 1.0))))
    return out


@settings(max_examples=80, deadline=None)
@given(flights(), st.sampled_from(sorted(SHIPPED)), st.floats(1.0, 20.0),
       st.sets(st.sampled_from(sorted(SHIPPED))))
def test_properties_over_random_flights(seq: list[Situation], start: str, dwell: float,
                                        no_model: set[str]):
    cfg = AutoProfileConfig(dwell_s=dwell)
    facts = {n: ProfileFacts(**{**f.__dict__, "model_ok": n not in no_model})
             for n, f in SHIPPED.items()}
    state = PolicyState(start)
    last = -math.inf
    for s in seq:
        before = state.current
        c = choose(s, facts, state, cfg)
        if c is None:
            assert state.current == before
            continue
        # never during take-off, landing or on the ground
        assert s.phase in FLYING_PHASES
        # never faster than one switch per dwell
        assert s.t_s - last >= dwell
        last = s.t_s
        # never a profile without a model, or whose v_max / range do not fit
        p = facts[c.profile]
        speed = max(s.commanded_speed_m_s, s.estimated_speed_m_s)
        if math.isfinite(s.committed_speed_m_s):  # ... nor the steps of the coming dwell
            speed = max(speed, s.committed_speed_m_s)
        assert p.model_ok
        usable = [f for f in facts.values() if f.model_ok and (
            not math.isfinite(s.altitude_m) or f.min_altitude_m + cfg.altitude_margin_m
            <= s.altitude_m <= f.max_altitude_m - cfg.altitude_margin_m)]
        if any(speed <= cfg.speed_fit * f.v_max_m_s for f in usable):
            assert speed <= cfg.speed_fit * p.v_max_m_s
        else:  # beyond every candidate: the closest to fitting
            assert p.v_max_m_s == max(f.v_max_m_s for f in usable)
        if math.isfinite(s.altitude_m):
            assert p.min_altitude_m + cfg.altitude_margin_m <= s.altitude_m
            assert s.altitude_m <= p.max_altitude_m - cfg.altitude_margin_m
        assert c.profile != before and c.reason
        assert state.current == c.profile
