"""A synthetic test vehicle that speaks the real protocol through the real GroundStationLink.

Its telemetry is made up but well-formed and self-consistent: the vehicle flies a circle of
radius ``R`` at speed ``V`` (so velocity, flow = v / altitude and the pose agree), the
doppler-angle heatmaps hold a blob at the doppler row of the velocity, and the forward
heatmap a blob at the range of an obstacle that comes and goes. Commands are executed on its
state and acknowledged like the real agent would (unknown profile -> refusal with the reason,
edited profile -> validated with the real profile module, mission start before upload ->
refusal). ``profile_auto on`` runs the agent's real policy
(:func:`onboard_agent.runtime.profile_policy.choose`) on the vehicle's own flight (a cruise
at ``V``) and reports the switch as an event with its reason, like the agent. It exists for
tests until the real agent (issue 8) replaces it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from onboard_agent.background import Background
from onboard_agent.errors import ConfigError
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.heatmap_frame import Heatmap, HeatmapKind, quantize
from onboard_agent.protocol import (
    Ack,
    Aiding,
    Avoidance,
    Battery,
    Command,
    Counters,
    Event,
    Flow,
    Link,
    MissionProgress,
    MissionStateName,
    Obstacles,
    Pose,
    Scene,
    SceneObstacle,
    Timings,
    VehicleState,
)
from onboard_agent.radar.profile import available_profiles, load_profile, profile_from_dict
from onboard_agent.runtime.gslink import GroundStationLink
from onboard_agent.runtime.profile_auto import profile_facts
from onboard_agent.runtime.profile_policy import (
    AutoProfileConfig,
    PolicyState,
    Situation,
    choose,
)

R, V, ALT = 2.0, 0.8, 1.5  # circle radius m, speed m/s, altitude m
V_MAX = 1.7  # doppler axis half-width of the synthetic heatmaps, m/s
STEP_S = 1.0  # seconds per synthetic mission step


def blob(rows: int, cols: int, r: float, c: float, width: float = 1.5) -> np.ndarray:
    """A Gaussian bump (0..1) centred at fractional row r, column c."""
    y, x = np.mgrid[0:rows, 0:cols]
    return np.exp(-((y - r) ** 2 + (x - c) ** 2) / (2 * width**2))


class SyntheticVehicle:
    def __init__(self, url: str, token: str, vehicle_id: str = "sim1", rate_hz: float = 40.0):
        self.vehicle_id = vehicle_id
        self.rate_hz = rate_hz
        self.profile = "40hz"
        self.profile_mode, self.profile_reason = "manual", ""
        self.mode, self.armed, self.recording = "POSCTL", True, False
        self.mission: dict[str, Any] | None = None
        self.mission_id: str | None = None
        self.mission_state: MissionStateName = "idle"
        self.mission_started = 0.0
        self.paused_at = 0.0
        self.profile_modified = False
        self.commands: list[Command] = []
        self.frame = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.link = GroundStationLink(
            url,
            vehicle_id,
            token,
            self.handle,
            profile=self.profile,
            profiles=available_profiles(),
            agent_version="synthetic-test",
            backoff_min_s=0.05,
            backoff_max_s=0.5,
        )
        self._thread = Background("synthetic-vehicle", self._run, join_timeout_s=5.0)

    def start(self) -> SyntheticVehicle:
        self.link.start()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.stop()
        self.link.stop()

    # ---- commands ---------------------------------------------------------------------------
    def handle(self, cmd: Command) -> Ack:
        with self._lock:
            self.commands.append(cmd)
            body = cmd.body
            if body.kind in ("profile_switch", "profile_edit") and self.profile_mode == "auto":
                return Ack.failure(cmd, f"{body.kind}: profile auto is on; pin a profile or "
                                        "turn auto off first")
            if body.kind == "profile_auto":
                return self._profile_auto(cmd)
            if body.kind == "profile_switch":
                if body.profile not in available_profiles():
                    return Ack.failure(cmd, f"unknown profile {body.profile!r}")
                self.profile, self.profile_modified = body.profile, False
                self._event("info", "profile", f"switched to {body.profile}")
                return Ack.success(cmd, switch_time_ms=12.5)
            if body.kind == "profile_edit":
                try:
                    prof = profile_from_dict(body.profile, "profile_edit")
                except ConfigError as exc:
                    return Ack.failure(cmd, str(exc))
                self.profile = prof.name
                self.profile_modified = prof.name in available_profiles() and (
                    prof.to_toml_dict() != load_profile(prof.name).to_toml_dict())
                return Ack.success(cmd, switch_time_ms=20.0)
            if body.kind == "mission_upload":
                if self.mission_state == "running":
                    return Ack.failure(cmd, "a mission is running; abort it first")
                try:
                    names = available_profiles() if self.profile_mode == "auto" else [
                        self.profile]  # auto: it would switch before a faster step
                    v_max = max(load_profile(n).down.v_max_m_s for n in names)
                    mission_from_dict(body.mission, body.mission_id, v_max)
                except ConfigError as exc:
                    return Ack.failure(cmd, str(exc))
                self.mission, self.mission_id = body.mission, body.mission_id
                self.mission_state, self.mission_started = "uploaded", 0.0
                return Ack.success(cmd, steps=self._steps())
            if body.kind == "mission_start":
                if self.mission is None:
                    return Ack.failure(cmd, "no mission uploaded")
                if self.mission_state == "paused":  # resume: the paused time does not count
                    self.mission_started += time.time() - self.paused_at
                elif self.mission_state == "running":
                    return Ack.failure(cmd, "the mission is already running")
                else:
                    self.mission_started = time.time()
                self.mission_state, self.mode = "running", "OFFBOARD"
                self._mission_progress(time.time())
                return Ack.success(cmd)
            if body.kind == "mission_pause":
                if self.mission_state not in ("running", "paused"):
                    return Ack.failure(cmd, f"mission is {self.mission_state}, not running")
                if self.mission_state == "running":
                    self.mission_state, self.paused_at = "paused", time.time()
                self._mission_progress(time.time())
                return Ack.success(cmd)
            if body.kind == "mission_abort":
                self.mission_state, self.mode = "aborted", "POSCTL"
                self._event("warning", "mission", "mission aborted by operator")
                self._mission_progress(time.time())
                return Ack.success(cmd)
            if body.kind == "land":
                active = self.mission_state in ("running", "paused")
                self.mission_state = "aborted" if active else self.mission_state
                self.mode = "AUTO.LAND"
                self._mission_progress(time.time())
                return Ack.success(cmd)
            self.recording = body.on
            return Ack.success(cmd)

    def _profile_auto(self, cmd: Command) -> Ack:
        body = cmd.body
        assert body.kind == "profile_auto"
        if body.mode == "pin":
            if body.profile not in available_profiles():
                return Ack.failure(cmd, f"unknown profile {body.profile!r}")
            self.profile, self.profile_mode = body.profile, "manual"
            self.profile_reason = f"operator pinned {body.profile}"
        elif body.mode == "off":
            self.profile_mode, self.profile_reason = "manual", "operator turned auto off"
        else:
            self.profile_mode, self.profile_reason = "auto", "operator turned auto on"
            facts = {n: profile_facts(load_profile(n), True) for n in available_profiles()}
            here = Situation(t_s=time.monotonic(), phase="cruise", commanded_speed_m_s=V,
                             estimated_speed_m_s=V, altitude_m=ALT)
            choice = choose(here, facts, PolicyState(self.profile), AutoProfileConfig())
            if choice is not None:
                self._event("info", "profile", f"auto {self.profile} -> {choice.profile}: "
                                               f"{choice.reason}")
                self.profile, self.profile_reason = choice.profile, choice.reason
        return Ack.success(cmd, mode=self.profile_mode, profile=self.profile,
                           reason=self.profile_reason)

    def _steps(self) -> int:
        steps = (self.mission or {}).get("steps")
        return len(steps) if isinstance(steps, list) else 1

    def _event(self, level: str, source: str, text: str) -> None:
        self.link.send(Event(t=time.time(), level=level, source=source, text=text))  # type: ignore[arg-type]

    # ---- telemetry --------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                self._tick(time.time())
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _tick(self, t: float) -> None:
        send, k = self.link.send, self.frame
        self.frame += 1
        w = V / R
        yaw = w * t
        north, east = R * math.cos(yaw), R * math.sin(yaw)
        vn, ve = -V * math.sin(yaw), V * math.cos(yaw)
        send(
            Flow(
                t=t,
                frame=k,
                vx=vn,
                vy=ve,
                flow_x=vn / ALT,
                flow_y=ve / ALT,
                altitude=ALT,
                quality=255,
            )
        )
        send(
            Timings(
                t=t,
                pipeline="down",
                frame=k,
                stages_ms={"dsp": 1.2, "inference": 0.6, "mavlink": 0.05, "total": 1.9},
            )
        )
        rows, cols = 24, 24
        for kind, v in ((HeatmapKind.DOWN_X, vn), (HeatmapKind.DOWN_Y, ve)):
            r = (v + V_MAX) / (2 * V_MAX) * (rows - 1)
            px = quantize(blob(rows, cols, r, cols / 2 + 6 * math.sin(yaw)), 0.0, 1.0)
            send(Heatmap(kind, k, t, px, (0.0, 1.0), (-V_MAX, V_MAX), (-60.0, 60.0)))
        # heading along the velocity (yaw about NED down = yaw + 90 deg on the circle)
        qw, qz = math.cos((yaw + math.pi / 2) / 2), math.sin((yaw + math.pi / 2) / 2)
        send(Pose(t=t, position=(north, east, -ALT), q_wxyz=(qw, 0.0, 0.0, qz)))
        if k % 4 == 0:
            p_center = 0.5 + 0.5 * math.sin(t)
            p_left, p_right = 0.1, 0.9 * (k % 40 < 20)
            send(Obstacles(t=t, frame=k, p_left=p_left, p_center=p_center, p_right=p_right))
            rng = 1.0 + 0.8 * math.sin(t)
            front = blob(60, 91, rng / 3.0 * 59, 45 + 20 * math.sin(t / 2), width=3.0)
            send(Heatmap(HeatmapKind.FRONT, k, t, quantize(front, 0, 1), (0, 1), (0, 3), (-45, 45)))
            action = "stop" if p_center > 0.8 else "continue"
            send(
                Avoidance(
                    t=t,
                    action=action,
                    vx=0.0 if action == "stop" else V,
                    vy=0.0,
                    vz=0.0,
                    yaw_rate=0.0,
                    reason=f"p_center={p_center:.2f}",
                    memory=[(north + 1.0, east + 0.05 * i) for i in range(-4, 5)],
                )
            )
        if k % 20 == 0:
            send(
                Pose(
                    t=t,
                    source="truth",
                    position=(north + 0.05, east, -ALT),
                    q_wxyz=(qw, 0.0, 0.0, qz),
                )
            )
            send(
                VehicleState(
                    t=t,
                    mode=self.mode,
                    armed=self.armed,
                    aiding=Aiding(flow=True, range=True, baro=True),
                    battery=Battery(voltage_v=15.8, remaining=0.8),
                    link=Link(px4_age_s=0.1, down_radar_age_s=0.02, front_radar_age_s=0.05),
                    profile=self.profile,
                    profile_modified=self.profile_modified,
                    profile_mode=self.profile_mode,  # type: ignore[arg-type]
                    profile_reason=self.profile_reason,
                    recording=self.recording,
                )
            )
            send(
                Counters(
                    t=t,
                    values={
                        "frames": k + 1,
                        "late": 0,
                        "dropped": 0,
                        "telemetry_dropped": self.link.stats()["dropped"],
                    },
                )
            )
            self._mission_progress(t)
        if k % 80 == 0:
            send(
                Scene(
                    obstacles=[
                        SceneObstacle(shape="box", center=(3.0, 0.0, -1.0), size=(0.5, 2.0, 2.0)),
                        SceneObstacle(
                            shape="cylinder", center=(0.0, 3.0, -1.0), size=(0.4, 0.4, 2.0)
                        ),
                    ]
                )
            )

    def _mission_progress(self, t: float) -> None:
        steps = self._steps() if self.mission is not None else 0
        now = t if self.mission_state != "paused" else self.paused_at
        step = int((now - self.mission_started) / STEP_S) if self.mission_started else 0
        if self.mission_state == "running" and step >= steps:
            self.mission_state, step, self.mode = "done", steps - 1, "POSCTL"
            self._event("info", "mission", "mission complete")
        step = min(step, max(0, steps - 1))
        elapsed = (now - self.mission_started) % STEP_S if self.mission_state in (
            "running", "paused") else 0.0
        self.link.send(
            MissionProgress(
                t=t,
                state=self.mission_state,
                mission_id=self.mission_id,
                step=max(0, step),
                steps=steps,
                step_elapsed_s=elapsed,
            )
        )


def connected_vehicle(agent_url: str, token: str) -> Iterator[SyntheticVehicle]:
    """A started SyntheticVehicle connected to the station (for fixtures), stopped after."""
    v = SyntheticVehicle(agent_url, token).start()
    assert v.link.wait_connected(5), v.link.last_error
    yield v
    v.stop()
