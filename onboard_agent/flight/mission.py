"""Velocity missions: a waypoint-free list of steps, validated before anything flies.

A mission file (TOML or JSON) has ``name``, optional ``description``, a ``[limits]`` table
(:class:`MissionLimits`) and a ``[[steps]]`` array; each step has ``type`` and its fields
(all body frame: ``vx`` forward, ``vy`` right, ``vz`` DOWN in m/s; yaw rates in deg/s,
positive = clockwise from above; durations in s; altitudes in m above the take-off point):

=====================  ====================================================================
``takeoff``            ``altitude_m``, ``climb_m_s`` (0.5) — arm in OFFBOARD and climb
``hover``              ``duration_s`` — hold position (the executor's position hold)
``velocity``           ``vx``, ``vy``, ``vz``, ``yaw_rate_deg_s``, ``duration_s``
``turn``               ``angle_deg`` (+ = right), ``rate_deg_s`` (30) — yaw in place
``forward_until_blocked``  ``speed_m_s``, ``timeout_s`` — fly forward until the center
                       sector is blocked (or the timeout)
``explore``            ``speed_m_s``, ``duration_s`` — the reactive avoidance policy
``land``               ``descend_m_s`` (0.5) — descend until landed and disarmed
=====================  ====================================================================

Rules checked by :func:`validate_mission` (every violation is listed, naming the step, the
field, the value and the limit): all numbers finite and numbers (a string or a boolean is
not one); the first step is ``takeoff``, the last
is ``land`` and no step flies after a ``land``; horizontal speeds <= the speed limit =
min(``limits.max_speed_m_s``, the profile's ``v_max_m_s``); vertical speeds and yaw rates
within limits; the planned altitude (dead-reckoned through the steps) stays inside
[``min_altitude_m``, ``max_altitude_m``]; each duration within (0, ``max_step_s``] and the
planned total within ``max_duration_s``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from onboard_agent.errors import ConfigError
from onboard_agent.tomlio import load_model, read_toml

_CFG = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)  # "0.2", true: no numbers
Duration = Annotated[float, Field(gt=0, le=3600, description="s")]


class MissionLimits(BaseModel):
    model_config = _CFG

    max_speed_m_s: float = Field(default=1.0, gt=0, le=10, description="horizontal, m/s")
    max_vertical_m_s: float = Field(default=0.7, gt=0, le=3, description="m/s")
    max_yaw_rate_deg_s: float = Field(default=60.0, gt=0, le=180, description="deg/s")
    min_altitude_m: float = Field(default=0.3, ge=0, le=100, description="m, while flying")
    max_altitude_m: float = Field(default=3.0, gt=0, le=100, description="m")
    max_step_s: float = Field(default=300.0, gt=0, le=3600, description="one step, s")
    max_duration_s: float = Field(default=900.0, gt=0, le=7200, description="whole mission, s")


class Takeoff(BaseModel):
    model_config = _CFG
    type: Literal["takeoff"]
    altitude_m: float = Field(gt=0, le=100)
    climb_m_s: float = Field(default=0.5, gt=0, le=3)


class Hover(BaseModel):
    model_config = _CFG
    type: Literal["hover"]
    duration_s: Duration


class Velocity(BaseModel):
    model_config = _CFG
    type: Literal["velocity"]
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate_deg_s: float = 0.0
    duration_s: Duration


class Turn(BaseModel):
    model_config = _CFG
    type: Literal["turn"]
    angle_deg: float = Field(ge=-720, le=720)
    rate_deg_s: float = Field(default=30.0, gt=0, le=180)


class ForwardUntilBlocked(BaseModel):
    model_config = _CFG
    type: Literal["forward_until_blocked"]
    speed_m_s: float = Field(gt=0, le=10)
    timeout_s: Duration


class Explore(BaseModel):
    model_config = _CFG
    type: Literal["explore"]
    speed_m_s: float = Field(gt=0, le=10)
    duration_s: Duration


class Land(BaseModel):
    model_config = _CFG
    type: Literal["land"]
    descend_m_s: float = Field(default=0.5, gt=0, le=3)


Step = Annotated[
    Takeoff | Hover | Velocity | Turn | ForwardUntilBlocked | Explore | Land,
    Field(discriminator="type"),
]


class Mission(BaseModel):
    """A parsed mission (fields only; :func:`validate_mission` checks the plan)."""

    model_config = _CFG

    name: str = Field(min_length=1, max_length=80)
    description: str = ""
    limits: MissionLimits = Field(default_factory=MissionLimits)
    steps: list[Step] = Field(min_length=2, max_length=200)

    def speed_limit(self, profile_v_max_m_s: float) -> float:
        """Horizontal speed limit = min(configured limit, the profile's v_max), m/s."""
        return min(self.limits.max_speed_m_s, profile_v_max_m_s)


def step_seconds(step: Any) -> float:
    """Planned duration of a step (take-off/land estimated from their speeds), s."""
    if isinstance(step, Takeoff):
        return step.altitude_m / step.climb_m_s + 2.0
    if isinstance(step, Land):
        return 10.0
    if isinstance(step, Turn):
        return abs(step.angle_deg) / step.rate_deg_s
    if isinstance(step, ForwardUntilBlocked):
        return step.timeout_s
    return float(step.duration_s)


def validate_mission(mission: Mission, profile_v_max_m_s: float) -> list[str]:
    """Every rule the mission breaks, one message each (empty = flyable)."""
    if not (math.isfinite(profile_v_max_m_s) and profile_v_max_m_s > 0):
        raise ValueError(f"profile v_max {profile_v_max_m_s!r} m/s must be a positive number")
    lim = mission.limits
    vmax = mission.speed_limit(profile_v_max_m_s)
    why_v = (f"limit {vmax:g} m/s = min(limits.max_speed_m_s {lim.max_speed_m_s:g}, "
             f"profile v_max {profile_v_max_m_s:.3g})")
    p: list[str] = []
    if lim.min_altitude_m >= lim.max_altitude_m:
        p.append(f"limits.min_altitude_m {lim.min_altitude_m:g} must be below "
                 f"limits.max_altitude_m {lim.max_altitude_m:g}")
    steps = mission.steps
    if not isinstance(steps[0], Takeoff):
        p.append(f"steps[0]: the first step must be 'takeoff', got {steps[0].type!r}")
    if not isinstance(steps[-1], Land):
        p.append(f"steps[{len(steps) - 1}]: the last step must be 'land', got {steps[-1].type!r}")
    alt = 0.0
    airborne = False
    total = 0.0
    for i, s in enumerate(steps):
        at = f"steps[{i}] ({s.type})"
        secs = step_seconds(s)
        total += secs
        if not isinstance(s, Takeoff | Land) and secs > lim.max_step_s:
            p.append(f"{at}: duration {secs:g} s exceeds limits.max_step_s {lim.max_step_s:g}")
        if isinstance(s, Takeoff):
            if airborne:
                p.append(f"{at}: already in the air (take off only from the ground)")
            if s.climb_m_s > lim.max_vertical_m_s:
                p.append(f"{at}.climb_m_s: {s.climb_m_s:g} exceeds limits.max_vertical_m_s "
                         f"{lim.max_vertical_m_s:g}")
            alt, airborne = s.altitude_m, True
        elif not airborne:
            p.append(f"{at}: the vehicle is on the ground here; only 'takeoff' can come next")
            continue
        elif isinstance(s, Land):
            if s.descend_m_s > lim.max_vertical_m_s:
                p.append(f"{at}.descend_m_s: {s.descend_m_s:g} exceeds "
                         f"limits.max_vertical_m_s {lim.max_vertical_m_s:g}")
            alt, airborne = 0.0, False
            continue
        elif isinstance(s, Velocity):
            h = math.hypot(s.vx, s.vy)
            if h > vmax:
                p.append(f"{at}.vx/vy: horizontal speed {h:.3g} m/s exceeds the {why_v}")
            if abs(s.vz) > lim.max_vertical_m_s:
                p.append(f"{at}.vz: {s.vz:g} m/s exceeds limits.max_vertical_m_s "
                         f"{lim.max_vertical_m_s:g}")
            if abs(s.yaw_rate_deg_s) > lim.max_yaw_rate_deg_s:
                p.append(f"{at}.yaw_rate_deg_s: {s.yaw_rate_deg_s:g} exceeds "
                         f"limits.max_yaw_rate_deg_s {lim.max_yaw_rate_deg_s:g}")
            alt -= s.vz * s.duration_s
        elif isinstance(s, Turn):
            if s.rate_deg_s > lim.max_yaw_rate_deg_s:
                p.append(f"{at}.rate_deg_s: {s.rate_deg_s:g} exceeds "
                         f"limits.max_yaw_rate_deg_s {lim.max_yaw_rate_deg_s:g}")
            if s.angle_deg == 0:
                p.append(f"{at}.angle_deg: 0 turns nowhere")
        elif isinstance(s, ForwardUntilBlocked | Explore) and s.speed_m_s > vmax:
            p.append(f"{at}.speed_m_s: {s.speed_m_s:g} m/s exceeds the {why_v}")
        if airborne and not lim.min_altitude_m <= alt <= lim.max_altitude_m:
            p.append(f"{at}: planned altitude {alt:.3g} m leaves [limits.min_altitude_m "
                     f"{lim.min_altitude_m:g}, limits.max_altitude_m {lim.max_altitude_m:g}]")
    if total > lim.max_duration_s:
        p.append(f"steps: planned duration {total:.0f} s exceeds limits.max_duration_s "
                 f"{lim.max_duration_s:g}")
    return p


def mission_from_dict(data: dict[str, Any], source: str, profile_v_max_m_s: float) -> Mission:
    """Parse and validate; any problem raises :class:`ConfigError` naming ``source``."""
    mission = load_model(Mission, data, source)
    problems = validate_mission(mission, profile_v_max_m_s)
    if problems:
        raise ConfigError(problems, source)
    return mission


def load_mission(path: str | Path, profile_v_max_m_s: float) -> Mission:
    """Read a mission file (``.toml`` or ``.json``) and validate it."""
    path = Path(path)
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError("file not found", str(path)) from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"not valid JSON: {exc}", str(path)) from None
        if not isinstance(data, dict):
            raise ConfigError("the top level must be an object", str(path))
    else:
        data = read_toml(path)
    return mission_from_dict(data, str(path), profile_v_max_m_s)
