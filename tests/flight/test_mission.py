"""Mission schema and validation: shipped missions pass, bad ones fail with named fields."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard_agent.errors import ConfigError
from onboard_agent.flight.mission import load_mission, mission_from_dict
from onboard_agent.paths import CONFIGS
from onboard_agent.radar.profile import load_profile

V_MAX = load_profile("40hz").down.v_max_m_s


def _mission(*steps: dict[str, Any], **limits: float) -> dict[str, Any]:
    return {"name": "t", "limits": limits, "steps": [
        {"type": "takeoff", "altitude_m": 1.0}, *steps, {"type": "land"}]}


def _problems(data: dict[str, Any], v_max: float = V_MAX) -> str:
    with pytest.raises(ConfigError) as exc:
        mission_from_dict(data, "m.toml", v_max)
    return str(exc.value)


@pytest.mark.parametrize("path", sorted((CONFIGS / "missions").glob("*.toml")))
def test_shipped_missions_are_valid(path: Path) -> None:
    m = load_mission(path, V_MAX)
    assert m.steps[0].type == "takeoff" and m.steps[-1].type == "land"


def test_speed_limit_is_min_of_configured_and_profile() -> None:
    data = _mission({"type": "velocity", "vx": 1.5, "duration_s": 2}, max_speed_m_s=3.0)
    msg = _problems(data, v_max=1.2)
    assert "steps[1] (velocity).vx/vy" in msg and "1.5 m/s" in msg and "1.2 m/s" in msg
    assert "profile v_max 1.2" in msg
    # the same step is fine when both limits allow it
    assert mission_from_dict(data, "m.toml", 2.0).speed_limit(2.0) == 2.0
    msg = _problems(_mission({"type": "explore", "speed_m_s": 0.9, "duration_s": 5},
                             max_speed_m_s=0.8))
    assert "steps[1] (explore).speed_m_s: 0.9 m/s exceeds the limit 0.8 m/s" in msg


def test_non_finite_numbers_rejected_from_toml(tmp_path: Path) -> None:
    p = tmp_path / "nan.toml"
    p.write_text('name = "x"\n[[steps]]\ntype = "takeoff"\naltitude_m = 1\n'
                 '[[steps]]\ntype = "velocity"\nvx = nan\nduration_s = 1\n'
                 '[[steps]]\ntype = "land"\n')
    with pytest.raises(ConfigError) as exc:
        load_mission(p, V_MAX)
    assert "steps.1.velocity.vx" in str(exc.value) and "finite" in str(exc.value)


def test_structure_rules() -> None:
    msg = _problems({"name": "t", "steps": [{"type": "hover", "duration_s": 1},
                                            {"type": "land"}]})
    assert "steps[0]: the first step must be 'takeoff'" in msg
    msg = _problems({"name": "t", "steps": [{"type": "takeoff", "altitude_m": 1},
                                            {"type": "hover", "duration_s": 1}]})
    assert "the last step must be 'land'" in msg
    msg = _problems(_mission({"type": "land"}, {"type": "hover", "duration_s": 1}))
    assert "steps[2] (hover): the vehicle is on the ground" in msg


def test_altitude_plan_and_durations() -> None:
    msg = _problems(_mission({"type": "velocity", "vz": -0.5, "duration_s": 4},
                             max_altitude_m=2.0))
    assert "steps[1] (velocity): planned altitude 3 m leaves" in msg
    assert "limits.max_altitude_m 2" in msg
    msg = _problems(_mission({"type": "hover", "duration_s": 100}, max_step_s=60))
    assert "duration 100 s exceeds limits.max_step_s 60" in msg
    msg = _problems(_mission(*[{"type": "hover", "duration_s": 250}] * 4))
    assert "planned duration" in msg and "limits.max_duration_s 900" in msg
    msg = _problems(_mission({"type": "hover", "duration_s": -1}))
    assert "steps.1.hover.duration_s" in msg


def test_unknown_step_and_field_are_named() -> None:
    msg = _problems(_mission({"type": "backflip"}))
    assert "steps.1" in msg and "backflip" in msg
    msg = _problems(_mission({"type": "hover", "duration_s": 1, "speed": 3}))
    assert "steps.1.hover.speed" in msg


def test_rates_and_vertical_limits() -> None:
    msg = _problems(_mission({"type": "turn", "angle_deg": 90, "rate_deg_s": 120}))
    assert "steps[1] (turn).rate_deg_s: 120 exceeds limits.max_yaw_rate_deg_s 60" in msg
    msg = _problems(_mission({"type": "velocity", "vz": 1.0, "duration_s": 0.2}))
    assert "steps[1] (velocity).vz: 1 m/s exceeds limits.max_vertical_m_s 0.7" in msg


def test_json_missions_load(tmp_path: Path) -> None:
    p = tmp_path / "m.json"
    p.write_text(json.dumps(_mission({"type": "hover", "duration_s": 2})))
    assert load_mission(p, V_MAX).steps[1].type == "hover"
    p.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="top level must be an object"):
        load_mission(p, V_MAX)


def test_cli_validate_reports_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[steps]]\ntype = "takeoff"\naltitude_m = 1\n'
                   '[[steps]]\ntype = "velocity"\nvx = 9\nduration_s = 1\n'
                   '[[steps]]\ntype = "land"\n')
    code = "from batmobility.cli import main; main()"
    r = subprocess.run([sys.executable, "-c", code, "mission", "validate", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "steps[1] (velocity).vx/vy: horizontal speed 9 m/s exceeds" in r.stderr
    assert "Traceback" not in r.stderr
    ok = subprocess.run([sys.executable, "-c", code, "mission", "validate",
                         str(CONFIGS / "missions" / "square.toml")],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "valid mission 'square'" in ok.stdout


@given(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(0.3, 2.0), st.floats(0.5, 3.0))
def test_speed_rule_matches_the_effective_limit(vx: float, vy: float, v_max: float,
                                                configured: float) -> None:
    data = _mission({"type": "velocity", "vx": vx, "vy": vy, "duration_s": 1},
                    max_speed_m_s=configured)
    limit = min(v_max, configured)
    speed = math.hypot(vx, vy)
    if speed <= limit:
        assert mission_from_dict(data, "m", v_max).speed_limit(v_max) == limit
    else:
        assert "horizontal speed" in _problems(data, v_max)
