"""The onboard agent: radar -> perception -> PX4, with missions, failsafes and the station link.

Threads (``docs/runtime.md``):

- ``down`` (flight-critical): frames of the downward source -> :class:`DownwardPipeline` ->
  ``FlowSender.send`` (OPTICAL_FLOW_RAD + DISTANCE_SENSOR). It never waits on anything but
  its own radar: telemetry goes to the non-blocking :class:`GroundStationLink` queue, rate
  limited per stream, and recordings to a bounded queue drained by its own thread.
- ``front``: frames of the forward source -> :class:`ForwardPipeline` -> ``Avoidance.update``.
- ``housekeeping``: vehicle state, counters and the ground-station heartbeat for failsafes.
- the mission executor (when a mission runs), the MAVLink link and the station link threads.

Profile switches (:meth:`Agent.switch_profile`) run on the caller's thread: the new pipeline
is built first (validated, model preloaded), the radar is stopped and restarted with the new
configuration, the FIFO starts empty, and PX4 sees quality 0 (FlowSender keep-alive) until
the first update of the new profile. If the new source cannot be opened the old profile is
restored. The Profile object itself goes to the source factory (a custom profile from the
station included: no file is written or read back).

The agent composes and runs; the rest lives beside it: protocol messages of its state in
:mod:`~onboard_agent.runtime.station_telemetry`, station commands (a dispatch table) in
:mod:`~onboard_agent.runtime.commands`, missions in :mod:`~onboard_agent.runtime.missions`,
counters and stage times in :mod:`~onboard_agent.runtime.stats`.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from onboard_agent import __version__
from onboard_agent import protocol as proto
from onboard_agent.background import Background, set_nice
from onboard_agent.errors import ConfigError, UserError
from onboard_agent.flight.avoidance import ObstacleReading
from onboard_agent.flight.params import range_hold_s
from onboard_agent.flight.stack import FlightStack
from onboard_agent.inference import COLLISION_MODEL, collision_model, flow_model
from onboard_agent.paths import collision_model_file
from onboard_agent.radar.capture import CaptureError
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import Profile, load_profile, shipped_profile
from onboard_agent.radar.receiver import RawFrame
from onboard_agent.radar.source import (
    RadarSilent,
    RadarSource,
    UrlOpener,
    frames_through_silence,
    open_source,
    url_for_profile,
)
from onboard_agent.runtime import station_telemetry as telemetry
from onboard_agent.runtime import stats
from onboard_agent.runtime.commands import CommandHandler, command_table
from onboard_agent.runtime.config import AgentConfig
from onboard_agent.runtime.gslink import GroundStationLink
from onboard_agent.runtime.missions import MissionControl
from onboard_agent.runtime.pipeline import (
    DownUpdate,
    DownwardPipeline,
    ForwardPipeline,
    FrontUpdate,
    check_stream,
    single_threaded_blas,
)
from onboard_agent.runtime.profile_auto import AutoProfile, profile_facts
from onboard_agent.runtime.recorder import Recorder

log = logging.getLogger("batmobility.agent")
LATENCY_WINDOW = 200_000  # updates kept for latency statistics (> 1 h at 50 Hz)
STAGE_WINDOW = 60_000  # updates kept for stage statistics (20 min at 50 Hz, 1.4 MB)
DOWN_NICE = -10
"""Nice value of the downward thread and its radar's receive thread: the kernel then runs
them ahead of the other threads and processes on the computer when a frame completes. Needs
root, CAP_SYS_NICE or RLIMIT_NICE >= 30 (``LimitNICE=-10`` in a systemd unit); without it
they stay at 0 and the agent says so in an event."""

SourceFactory = Callable[[str, Profile], RadarSource]
"""(role "down" | "front", profile) -> an opened radar source following that profile."""
GIL_SWITCH_INTERVAL_S = 0.0005


class RadarControl(Protocol):
    """Who stops and restarts the radars when the profile changes. Without one the agent
    opens its configured sources and runs its own radar threads; a flight on a simulated
    clock (:mod:`batmobility.lockstep`) renders and delivers the frames itself."""

    def stop_radars(self) -> None:
        """Stop both radars; frames not yet delivered are dropped (the FIFO restarts)."""

    def start_radars(self, profile: Profile) -> None:
        """Start both radars on ``profile``; raises UserError when a radar cannot start."""


class Agent:
    """The onboard agent (see module docstring). ``start()``, then ``stop()``."""

    def __init__(self, config: AgentConfig, source_factory: SourceFactory | None = None,
                 stack: FlightStack | None = None, open_url: UrlOpener = open_source,
                 radars: RadarControl | None = None) -> None:
        single_threaded_blas()
        self.config = config
        self.models_dir = config.models_dir
        self._source_factory = source_factory or self._open_configured
        self._open_url = open_url  # the composition layer passes one that knows sim://
        self._radars = radars
        self.counters = stats.Counters()
        # frame complete -> MAVLink sent (ms) of the newest updates; bounded memory in flight
        self.latencies_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.stage_times = stats.StageTimes(STAGE_WINDOW)
        self._throttle = stats.Throttle(1.0)
        self.switch_times_ms: list[float] = []
        self.events: deque[proto.Event] = deque(maxlen=500)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._profiles: dict[str, Profile] = {}
        self._down_pipes: dict[str, DownwardPipeline] = {}
        self.profile = self._load_profile(config.profile)
        self._modified_for: Profile | None = None  # the profile _modified was computed for
        self._modified = False
        self.down_pipe = self._pipeline(self.profile)
        self._preload_warnings: list[str] = []
        for name in config.preload_profiles:
            try:  # other profiles are an optimisation: switching to one without a model
                self._pipeline(self._load_profile(name))  # is refused with the reason
            except ConfigError as exc:
                self._preload_warnings.append(f"profile {name} not preloaded: {exc}")
        facts = {name: profile_facts(self._load_profile(name), name in self._down_pipes)
                 for name in config.profile_auto.candidates}
        self.auto = AutoProfile(config.profile_auto, self.profile.name, facts,
                                self._auto_switch, self.event)
        self.front_pipe: ForwardPipeline | None = None
        if config.sources.front:
            self.front_pipe = ForwardPipeline(self.profile, collision_model(self._collision_path))
        self.gs: GroundStationLink | None = None
        self._gs_seen_at = time.monotonic()
        gs_seen = self._gs_last_seen if config.groundstation.url else None
        self.stack = stack or FlightStack(
            config.mavlink, self.profile.update_rate_hz, mount=config.mount,
            setpoint_limits=config.limits, avoidance=config.avoidance,
            failsafe=config.failsafe, gs_last_seen=gs_seen,
        )
        self._fit_flow(self.profile)
        self.recorder = Recorder(config.recording.dir, config.recording.queue_frames)
        self.missions = MissionControl(self.stack, self._speed_cap, self.event, None)
        self.handle_command = CommandHandler(command_table(self, self.missions), self.counters,
                                             self.event)
        self._down_src: RadarSource | None = None
        self._front_src: RadarSource | None = None
        self._threads: dict[str, Background] = {}
        self.streams = telemetry.StationTelemetry(config.telemetry)
        self.last_down: DownUpdate | None = None
        self.last_front_t = -math.inf
        self.last_down_t = -math.inf
        self._down_handlers: list[Callable[[DownUpdate, float], None]] = []
        self._switch_started: float | None = None

    # ---- setup ---------------------------------------------------------------------------
    @property
    def _collision_path(self) -> Path:
        return collision_model_file(self.models_dir) if self.models_dir else COLLISION_MODEL

    def _load_profile(self, ref: str) -> Profile:
        if ref not in self._profiles:
            self._profiles[ref] = load_profile(ref)
        return self._profiles[ref]

    def _pipeline(self, profile: Profile) -> DownwardPipeline:
        key = profile.name
        if key not in self._down_pipes:
            path = profile.model_file(self.models_dir) if self.models_dir else None
            self._down_pipes[key] = DownwardPipeline(
                profile, flow_model(profile, path), self.config.quality
            )
        return self._down_pipes[key]

    def _open_configured(self, role: str, profile: Profile) -> RadarSource:
        url = self.config.sources.down if role == "down" else self.config.sources.front
        assert url is not None
        return self._open_url(url_for_profile(url, profile, role), profile)

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self, wait_px4_s: float = 10.0) -> Agent:
        """Connect to PX4 and the station, open the radars and start the pipelines.

        Also shortens the interpreter's GIL switch interval (process-wide) to
        :data:`GIL_SWITCH_INTERVAL_S`, so that the downward thread waits at most that long
        for a busy Python thread (telemetry, station link) instead of the default 5 ms.
        """
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        self.stack.start(wait_px4_s)
        gs = self.config.groundstation
        if gs.url:
            self.gs = GroundStationLink(
                gs.url, self.config.vehicle_id, gs.resolved_token(), self.handle_command,
                profile=self.profile.name, profiles=sorted(self._down_pipes),
                agent_version=__version__,
            )
            self.gs.start()
            self.missions.send = self.gs.send
        self._start_radars()
        if self.config.recording.on_start:
            self.start_recording()
        self._spawn("housekeeping", self._housekeeping, nice=10)
        self._spawn("profile-auto", self._run_auto, nice=10)
        # Everything allocated so far (modules, models, numba, buffers) lives as long as the
        # agent: move it out of the collector's reach, so that a full collection scans only
        # what is allocated from now on (measured: 13-110 ms pauses with ~290 000 objects,
        # each one stalling the downward thread, which cannot run while the collector holds
        # the interpreter).
        gc.collect()
        gc.freeze()
        self.event("info", "agent", f"agent {__version__} up, profile {self.profile.name}")
        for w in self._preload_warnings:
            self.event("warning", "agent", w)
        return self

    def stop(self) -> None:
        """Stop everything: the mission (vehicle left to PX4), radars, links, recording."""
        self._stop.set()
        self.missions.shutdown()
        for src in (self._down_src, self._front_src):
            if src is not None:
                src.close()
        for t in self._threads.values():
            t.stop()
        self.recorder.stop()
        if self.gs is not None:
            self.gs.stop()
        self.stack.close()

    def __enter__(self) -> Agent:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _report(self, level: str, text: str) -> None:
        self.event(level, "agent", text)

    def _spawn(self, name: str, target: Callable[[], None], nice: int = 0) -> None:
        t = Background(name, target, join_timeout_s=5.0, nice=nice, report=self._report)
        self._threads[name] = t
        t.start()

    def _start_down(self) -> None:
        self._down_src = self._source_factory("down", self.profile)
        check_stream(self._down_src, self.profile, "down")
        for tid in self._down_src.io_thread_ids():
            problem = set_nice(tid, DOWN_NICE)
            if problem is not None:
                self._report("warning", f"thread down radar receiver: {problem}")
        self._spawn("down", self._run_down, nice=DOWN_NICE)

    def _start_front(self) -> None:
        self._front_src = self._source_factory("front", self.profile)
        check_stream(self._front_src, self.profile, "front")
        self._spawn("front", self._run_front, nice=5)

    # ---- the downward (flight-critical) pipeline -----------------------------------------
    def _run_down(self) -> None:
        src = self._down_src
        assert src is not None
        pipe = self.down_pipe
        period = 1.0 / pipe.profile.update_rate_hz
        asm = CubeAssembler(src.radar)
        c = self.counters
        for raw in self._frames(src, "down"):
            t_got = time.perf_counter()
            t_frame = raw.t_complete or t_got
            if self._stop.is_set() or src is not self._down_src:
                break
            frame = asm.frame(raw)
            c.inc("down_frames")
            if frame.has_gaps:
                c.inc("down_gappy")
            self.recorder.offer("down", raw.data, frame.has_gaps)
            t_ready = time.perf_counter()
            up = pipe.process(frame, t_frame)
            self.deliver_down(up, int(time.time() * 1e6), time.monotonic())
            if up.health:
                self._report_health("down", up.health, up.reason)
            t_sent = time.perf_counter()
            latency = t_sent - t_frame
            st = up.stages
            row = self.stage_times.add(t_frame, (t_got, t_ready, st.get("dsp"),
                                                 st.get("inference"), st.get("quality"), t_sent))
            if latency > period:
                c.inc("down_late")
                self._report_late(latency, period, row)
            self.latencies_ms.append(latency * 1e3)
            if self._switch_started is not None and up.heatmap is not None:
                ms = (time.monotonic() - self._switch_started) * 1e3
                self.switch_times_ms.append(ms)
                self._switch_started = None
                self.event("info", "profile",
                           f"profile {pipe.profile.name}: first heatmap {ms:.0f} ms after the "
                           "switch command (radar restart + FIFO fill)")
            gs = self.gs
            if gs is not None and gs.connected:
                self.streams.down(gs, up, pipe.axes, t_sent)

    def _fit_flow(self, prof: Profile) -> None:
        """The flow sender's rate and range hold for ``prof`` (flight/params.py)."""
        self.stack.flow.rate_hz = prof.update_rate_hz
        self.stack.flow.range_hold_s = range_hold_s(prof)

    def deliver_down(self, up: DownUpdate, t_us: int, now: float) -> None:
        """One downward update's step after the pipeline, the same in real time and in
        lockstep: flow + range to PX4 (integration time = the span of its chirps), counters,
        the newest update (``now``: ``last_down_t``, s)."""
        self.stack.flow.send(t_us, up.vx, up.vy, up.altitude, up.quality,
                             round(up.window_s * 1e6))
        c = self.counters
        c.inc("flow_sent")
        c.inc("down_updates")
        if up.health:
            c.inc("down_unhealthy")
        if up.valid:
            c.inc("down_valid")
        self.last_down = up
        self.last_down_t = now
        for handler in self._down_handlers:
            handler(up, now)

    def on_down(self, handler: Callable[[DownUpdate, float], None]) -> None:
        """Call ``handler(update, now)`` after each downward update went to PX4 (on the
        downward radar's thread; ``now`` as ``last_down_t``, s)."""
        self._down_handlers.append(handler)

    def deliver_front(self, up: FrontUpdate, now: float) -> None:
        """One forward update's step after the pipeline: obstacle probabilities to the
        avoidance, counters (``now``: ``last_front_t``, s)."""
        if up.health:
            self.counters.inc("front_unhealthy")
        self.stack.avoidance.update(ObstacleReading(self.stack.clock.now(), *up.probabilities,
                                                    up.returns))
        self.counters.inc("front_updates")
        self.last_front_t = now

    def _frames(self, src: RadarSource, role: str) -> Iterator[RawFrame]:
        """The source's frames; a silence is an error event and ``<role>_silent``, not the end
        of the pipeline (the flow failsafe acts on the missing updates meanwhile)."""
        def silent(exc: RadarSilent) -> None:
            self.counters.inc(f"{role}_silent")
            self.event("error", role, f"{exc}; still listening")

        def resumed(seconds: float) -> None:
            self.event("info", role, f"radar data again after {seconds:.1f} s of silence")

        return frames_through_silence(src, self._stop, silent, resumed)

    def _report_health(self, role: str, kind: str, reason: str) -> None:
        """A warning for a frame the input-health check refused, at most one a second per
        role and kind (the ``<role>_unhealthy`` counter has them all)."""
        if self._throttle.ready((role, kind)):
            self.event("warning", role, stats.health_text(role, kind, reason))

    def _report_late(self, latency: float, period: float, stage_ms: np.ndarray) -> None:
        """A warning saying where a late update spent its time, at most one a second."""
        if self._throttle.ready("late"):
            self.event("warning", "down", stats.late_text(latency, period, stage_ms))

    # ---- the forward pipeline ------------------------------------------------------------
    def _run_front(self) -> None:
        src = self._front_src
        assert src is not None and self.front_pipe is not None
        pipe = self.front_pipe
        asm = CubeAssembler(src.radar)
        period = 1.0 / pipe.profile.update_rate_hz
        for raw in self._frames(src, "front"):
            t_frame = raw.t_complete or time.perf_counter()
            if self._stop.is_set() or src is not self._front_src:
                break
            frame = asm.frame(raw)
            self.counters.inc("front_frames")
            self.recorder.offer("front", raw.data, frame.has_gaps)
            up = pipe.process(frame, t_frame)
            self.deliver_front(up, time.monotonic())
            if up.health:
                self._report_health("front", up.health, up.reason)
            if time.perf_counter() - t_frame > period:
                self.counters.inc("front_late")
            gs = self.gs
            if gs is not None and gs.connected:
                self.streams.front(gs, up, pipe.dsp)

    # ---- housekeeping --------------------------------------------------------------------
    def _gs_last_seen(self) -> float:
        """Clock time the station was last connected (failsafe input)."""
        if self.gs is not None and self.gs.connected:
            self._gs_seen_at = self.stack.clock.now()
        return self._gs_seen_at

    def _housekeeping(self) -> None:
        period = 1.0 / self.config.telemetry.state_hz
        while not self._stop.wait(period):
            self._gs_last_seen()
            gs = self.gs
            if gs is None or not gs.connected:
                continue
            gs.send(self.vehicle_state())
            pose = telemetry.estimate_pose(self.stack.telemetry.state)
            if pose is not None:
                gs.send(pose)
            av = self.stack.avoidance
            gs.send(telemetry.avoidance(av.log[-1] if av.log else None,
                                        self.stack.offboard.last_sent,
                                        av.map.points(self.stack.clock.now())))
            values = dict(self.counters.values)
            values.update({f"gs_{k}": v for k, v in gs.stats().items()})
            values.update(self.recorder.stats())
            values["px4_signature_rejects"] = self.stack.link.signature_rejects
            gs.send(telemetry.counters(values))

    def vehicle_state(self) -> proto.VehicleState:
        now, stack = time.monotonic(), self.stack
        return telemetry.vehicle_state(stack.telemetry.state, stack.link.heartbeat_age_s,
                                       now - self.last_down_t, now - self.last_front_t,
                                       self.profile.name, self.recorder.active,
                                       self.profile_modified, self.auto.mode,
                                       self.auto.reason)

    # ---- profile auto (onboard_agent.runtime.profile_auto) --------------------------------
    def _run_auto(self) -> None:
        period = self.config.profile_auto.period_s
        while not self.stack.clock.wait(self._stop, period):
            self.tick_auto()

    def tick_auto(self) -> None:
        """One step of the adaptive profile policy (it switches when it chooses), on the
        flight's clock; the ``profile-auto`` thread calls it every ``period_s``."""
        self.auto.tick(self.stack.clock.now(), dict(self.counters.values),
                       self.stack.telemetry.state, self.missions.executor, self.last_down)

    def _auto_switch(self, name: str, reason: str) -> None:
        self.switch_to(self._load_profile(name), reason=f"auto: {reason}")

    @property
    def profile_mode(self) -> str:
        return self.auto.mode

    def set_profile_mode(self, mode: str, pin: str | None = None) -> dict[str, Any]:
        """``profile_auto`` command: ``on``, ``off``, or ``pin`` a shipped profile (switch to
        it, auto off)."""
        detail: dict[str, Any] = {}
        if mode == "pin" and pin != self.profile.name:
            assert pin is not None
            was, self.auto.mode = self.auto.mode, "manual"  # no auto switch in between
            try:
                detail["switch_time_ms"] = self.switch_profile(pin)
            except UserError:
                self.auto.mode = was
                raise
        return {**detail, **self.auto.set_mode(mode, self.profile.name, pin)}

    def event(self, level: str, source: str, text: str) -> None:
        e = proto.Event(t=time.time(), level=level, source=source, text=text[:500])  # type: ignore[arg-type]
        self.events.append(e)
        log.log(logging.getLevelName(level.upper()), "%s: %s", source, text)
        if self.gs is not None:
            self.gs.send(e)

    # ---- recording ---------------------------------------------------------------------
    def set_recording(self, on: bool) -> dict[str, Any]:
        if on:
            return {"path": str(self.start_recording())}
        self.recorder.stop()
        return {}

    def start_recording(self, notes: str = "") -> Path:
        try:
            return self.recorder.start(
                self.profile.name, {"down": self._down_src, "front": self._front_src}, notes
            )
        except CaptureError as exc:
            raise UserError(f"recording: {exc}") from None

    # ---- profiles ------------------------------------------------------------------------
    def switch_profile(self, ref: str) -> float:
        """Switch to a shipped profile, by name only (a station's profile_switch never names
        a file); returns the stop/start time in ms."""
        try:
            prof = shipped_profile(ref)
        except ConfigError as exc:
            raise UserError(f"profile_switch: {exc}") from None
        return self.switch_to(prof)

    @property
    def profile_modified(self) -> bool:
        """The active profile carries a shipped name but differs from that shipped profile
        (an edit applied with ``profile_edit``): the station shows "40hz (modified)"."""
        prof = self.profile
        if self._modified_for is not prof:
            try:
                self._modified = (prof.to_toml_dict()
                                  != shipped_profile(prof.name).to_toml_dict())
            except ConfigError:  # not a shipped name: a custom profile is its own
                self._modified = False
            self._modified_for = prof
        return self._modified

    def switch_to(self, prof: Profile, reason: str = "") -> float:
        """Switch the radars and pipelines to ``prof`` live; rolls back on failure. The
        Profile object itself goes to the source factory (no file in between). ``reason``
        (an auto switch's) goes into the new recording's notes. Returns the stop / start
        time in ms of the flight's clock (a lockstep flight's radars model it)."""
        clock = self.stack.clock
        with self._lock:
            t0, c0 = time.monotonic(), clock.now()
            try:
                pipe = self._pipeline(prof)
            except (ConfigError, ValueError) as exc:
                raise UserError(f"profile {prof.name}: no usable flow model: {exc}") from None
            old = (self.profile, self.down_pipe, self.front_pipe)
            front_pipe = None
            if self.front_pipe is not None:
                front_pipe = ForwardPipeline(prof, self.front_pipe.model)
            self._stop_radars()
            self.profile, self.down_pipe = prof, pipe
            self.front_pipe = front_pipe
            pipe.reset()
            self._fit_flow(prof)
            try:
                self._start_radars()
            except UserError as exc:
                self.counters.inc("switch_failures")
                self._stop_radars()
                self.profile, self.down_pipe, self.front_pipe = old
                self._fit_flow(self.profile)
                self.down_pipe.reset()
                self._start_radars()
                raise UserError(f"switch to {prof.name} failed, kept {self.profile.name}: "
                                f"{exc}") from None
            if self.recorder.active:  # the cfg changed: a new capture folder per profile
                self.start_recording(reason)
            self.auto.switched(prof.name, c0)
            ms = round((clock.now() - c0) * 1e3, 1)
            self._switch_started = t0
            self.counters.inc("switches")
            self.event("info", "profile", f"switched to {prof.name} in {ms:.0f} ms "
                                          f"(radar restarted, FIFO flushed)")
            return ms

    def _stop_radars(self) -> None:
        if self._radars is not None:
            self._radars.stop_radars()
        else:
            self._stop_sources()

    def _start_radars(self) -> None:
        if self._radars is not None:
            self._radars.start_radars(self.profile)
            return
        self._start_down()
        if self.front_pipe is not None:
            self._start_front()

    def _stop_sources(self) -> None:
        for name, attr in (("down", "_down_src"), ("front", "_front_src")):
            src = getattr(self, attr)
            setattr(self, attr, None)
            if src is not None:
                src.close()
            t = self._threads.pop(name, None)
            if t is not None:
                t.stop()

    # ---- missions (MissionControl holds them: agent.missions) ------------------------------
    def _speed_cap(self) -> float:
        """Mission speed limit: the profile's v_max, in auto mode the largest v_max among
        the candidates the policy can choose (it switches before a faster step, lookahead)."""
        v_max = self.profile.down.v_max_m_s
        if self.auto.mode == "auto":
            v_max = max([v_max] + [f.v_max_m_s for f in self.auto.facts.values() if f.model_ok])
        return min(v_max, self.config.limits.max_horizontal_m_s)

    # ---- reporting -----------------------------------------------------------------------
    def latency_summary(self) -> dict[str, float]:
        return stats.latency_summary(self.latencies_ms)
