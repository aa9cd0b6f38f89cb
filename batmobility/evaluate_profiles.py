"""``batmobility evaluate flight --segment-seeds N``: fixed profiles against ``auto``.

One mission (:func:`segment_mission`) with hover, slow cruise (0.4 m/s) and fast cruise
(1.75 m/s commanded; the vehicle reaches 1.71-1.81 m/s, above the 15 and 30 Hz profiles'
unambiguous velocity of 1.62 m/s for 0.4-0.9 s of each fast step), flown in closed loop in
the simulated arena (the demo's full stack) with each fixed profile and with ``auto``, on
each floor and seed. :func:`segment_flight` flies one and
returns a :class:`SegmentRun` (per segment: flow error at capture and now, hold deviation,
late updates, no-flow fraction; per run: collisions, switches with their reasons, a
timeline).

Two flow errors. *At capture* (lockstep runs): each valid update's velocity against the true
velocity averaged over the chirps it came from (``window_s`` ending
:data:`~batmobility.lockstep.PROCESSING_S` before the update left the pipeline), the error
PX4 fuses, since EKF2 places every flow sample at its own time (``EKF2_OF_DELAY`` and the
integration time, docs/px4.md), and the error a capture's evaluation measures. *Now*: the
newest valid velocity against the true velocity, sampled at :data:`SAMPLE_HZ`: the age of the
estimate counts as error.

The mission's speed rule (horizontal speed <= the profile's v_max) would refuse the fast
cruise for the 15 and 30 Hz profiles; the evaluation waives it for them (the mission is
validated against the fastest profile) so that every profile flies the same mission and the
fast segment shows what the rule protects against. ``auto`` is uploaded the normal way.
By default every run flies in lockstep (:mod:`batmobility.lockstep`: simulated time, the
same run for the same seed, ``auto``'s switches included); ``lockstep=False`` runs are real
time: on a loaded computer late updates and radar stalls change the result, so each records
the load average.

The vehicle is the demo's, with a quadrotor's rotor drag (:data:`EVAL_DRAG_PER_S`) instead of
SIH's 1/s: against SIH's drag PX4's velocity loop (P 1.8/s, I 0.4/s^2) holds 64 % of its
setpoint until its integrator catches up, so 1.84 m/s commanded (the 40 / 50 Hz v_max) reaches
1.44 m/s after 3 s and 1.62 m/s only after 7 s and 9.6 m, longer than the 6 m arena.
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from batmobility.demo import Demo, start_demo
from batmobility.lockstep import PROCESSING_S, LockstepDemo, start_lockstep
from onboard_agent.background import Background
from onboard_agent.flight.flow import FlowMount
from onboard_agent.flight.mission import mission_from_dict
from onboard_agent.radar.profile import load_profile
from onboard_agent.runtime.pipeline import DownUpdate
from onboard_agent.runtime.profile_policy import AutoProfileConfig
from onboard_agent.sim.px4.vehicle import TrueState

FAST_M_S = 1.75
"""The fast cruise's commanded speed, m/s: what the policy's 95 % fit of the 40 / 50 Hz v_max
(1.84 m/s) allows."""
FAST_S = 2.2
"""Each fast step's duration, s."""
SLOW_M_S = 0.4
TURN_DEG_S = 60.0
EVAL_DRAG_PER_S = 0.3
"""The evaluation vehicle's linear drag over mass, 1/s: the rotor drag identified on a ~1 kg
quadrotor (Faessler et al., RA-L 2018: 0.26-0.28 /s in x and y)."""
SAMPLE_HZ = 20.0
STALE_PERIODS = 3.0
"""An update older than this many frame periods counts as no flow (switch, FIFO fill)."""
HOLD_SETTLE_S = 1.0
"""The hold deviation is measured from this long after a hover step starts."""
SEGMENT_KINDS = ("hover", "slow cruise", "fast cruise")
SEGMENT_SPEEDS_M_S = {"hover": 0.0, "slow cruise": SLOW_M_S, "fast cruise": FAST_M_S}
FLOWN_FRACTION = 0.8
"""A velocity step counts as flown when the true speed reached this fraction of its commanded
speed. A leg that avoidance held back (its gate closed by an obstacle call, issue 20's false
alarms) is spent hovering: counted, it would lower its profile's cruise error by the hover's
small one, so a profile would score better for having been stopped."""


def segment_mission() -> tuple[dict[str, Any], list[str]]:
    """The mission and each step's segment kind ("" = take-off / landing, not a segment).

    Forward flight along the east-west line through the start point (2 m south of the
    arena centre, 1 m from the south wall, 2.6 m from the net and the panel), the forward
    radar looking where the vehicle goes: turn west, 1.8 m slowly, turn east, about 3.7 m
    fast, turn west, back fast (:data:`FAST_S` each, coming to rest about 1 m from the side
    walls), hovers between. The turns belong to no segment.

    Forward, because the avoidance sees only ahead: a sideways leg cut short by its gate (a
    false alarm in the right sector, issue 20's false alarms beyond 1 m, made one side
    "occupied" in a first version of this mission that flew the legs sideways) leaves the
    next leg to fly blind into a wall; flown forward, the next leg is watched."""
    steps: list[tuple[dict[str, Any], str]] = [
        ({"type": "takeoff", "altitude_m": 1.0}, ""),
        ({"type": "hover", "duration_s": 6.0}, "hover"),
        ({"type": "turn", "angle_deg": -90.0, "rate_deg_s": TURN_DEG_S}, ""),
        ({"type": "hover", "duration_s": 3.0}, "hover"),
        ({"type": "velocity", "vx": SLOW_M_S, "duration_s": 4.5}, "slow cruise"),
        ({"type": "hover", "duration_s": 3.0}, "hover"),
        ({"type": "turn", "angle_deg": 180.0, "rate_deg_s": TURN_DEG_S}, ""),
        ({"type": "hover", "duration_s": 3.0}, "hover"),
        ({"type": "velocity", "vx": FAST_M_S, "duration_s": FAST_S}, "fast cruise"),
        ({"type": "hover", "duration_s": 4.0}, "hover"),
        ({"type": "turn", "angle_deg": 180.0, "rate_deg_s": TURN_DEG_S}, ""),
        ({"type": "hover", "duration_s": 3.0}, "hover"),
        ({"type": "velocity", "vx": FAST_M_S, "duration_s": FAST_S}, "fast cruise"),
        ({"type": "hover", "duration_s": 4.0}, "hover"),
        ({"type": "land"}, ""),
    ]
    mission = {"name": "profile-segments",
               "description": "hover, slow cruise, fast cruise (profile evaluation)",
               "limits": {"max_speed_m_s": FAST_M_S, "max_altitude_m": 2.0},
               "steps": [s for s, _ in steps]}
    return mission, [k for _, k in steps]


@dataclass
class SegmentStats:
    """One segment kind of one run (all its steps together)."""

    kind: str
    flow_error_m_s: float  # now: mean |newest v_est - v_true| over the samples with flow
    flow_error_p95_m_s: float
    samples: int  # at SAMPLE_HZ
    no_flow_fraction: float  # samples without a fresh valid update
    speed_m_s: float  # mean true horizontal speed
    late_updates: int
    hold_deviation_m: float = math.nan  # hover: median horizontal deviation from its start
    profiles: dict[str, float] = field(default_factory=dict)  # share of samples per profile
    capture_error_m_s: float = math.nan  # at capture: time mean over the segment's updates
    legs_unflown: int = 0  # velocity steps below FLOWN_FRACTION of their speed: not counted


@dataclass
class SegmentRun:
    profile: str  # a fixed profile or "auto"
    floor: str
    seed: int
    state: str
    collisions: int
    min_clearance_m: float
    flow_error_m_s: float  # now, whole mission (segments weighted by the mission's time)
    segments: list[SegmentStats] = field(default_factory=list)
    capture_error_m_s: float = math.nan  # at capture, whole mission (the same weights)
    unflown_steps: list[int] = field(default_factory=list)  # mission steps not counted
    switches: list[str] = field(default_factory=list)  # "t=12.3 s: 15hz -> 40hz: reason"
    switch_times_s: list[float] = field(default_factory=list)
    min_switch_gap_s: float = math.inf
    closest: str = ""  # where the closest approach to a wall was (vehicle NE, m)
    load_avg: float = math.nan  # 1-min load average at the end of a real-time run
    timeline: list[tuple[float, float, float, float]] = field(default_factory=list)
    """(t s from take-off, update rate Hz, true speed m/s, flow error now m/s or NaN)."""
    capture_timeline: list[tuple[float, float]] = field(default_factory=list)
    """(t s from take-off, flow error at capture m/s) of each valid update."""

    def segment(self, kind: str) -> SegmentStats | None:
        return next((s for s in self.segments if s.kind == kind), None)


@dataclass
class Capture:
    """One valid downward update and the truth of its chirps (vehicle time, s; m/s)."""

    t_end: float  # the last chirp of the update's window, the flight's clock, s
    window_s: float
    vx: float
    vy: float
    step: int  # the mission step it was sent in
    period_s: float = 0.0  # its profile's update period: its weight in a time average
    error_m_s: float = math.nan  # |v - mean true velocity over the window| (array frame)
    t_vehicle: float = math.nan  # t_end in vehicle time, s


@dataclass
class _Sample:
    t: float
    step: int
    profile: str
    rate_hz: float
    speed_m_s: float
    error_m_s: float  # NaN: no fresh valid update
    late: int


def _array_velocity(vn: float, ve: float, yaw: float, mount: FlowMount
                    ) -> tuple[float, float]:
    """True NED velocity (m/s) -> the downward array frame (level flight, ``yaw`` rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return mount.body_to_array(c * vn + s * ve, -s * vn + c * ve)


def capture_errors(captures: list[Capture], truth: np.ndarray, mount: FlowMount,
                   offset_s: float = 0.0) -> None:
    """Set each capture's error against ``truth`` (rows: vehicle t s, north and east
    velocity m/s, yaw rad, at the vehicle's physics rate; vehicle t = clock + ``offset_s``):
    the true velocity averaged over the steps inside its window (the nearest step when none
    is)."""
    for c in captures:
        end = c.t_vehicle = c.t_end + offset_s
        rows = truth[(truth[:, 0] > end - c.window_s) & (truth[:, 0] <= end)]
        if not len(rows):
            rows = truth[[int(np.argmin(np.abs(truth[:, 0] - end)))]]
        ax, ay = _array_velocity(float(rows[:, 1].mean()), float(rows[:, 2].mean()),
                                 float(rows[:, 3].mean()), mount)
        c.error_m_s = math.hypot(c.vx - ax, c.vy - ay)


def segment_flight(profile: str, floor: str, seed: int, models_dir: Path | None = None,
                   auto: dict[str, Any] | None = None, timeout_s: float = 150.0,
                   lockstep: bool = True) -> SegmentRun:
    """Fly :func:`segment_mission` once. ``profile``: a fixed profile, or ``"auto"`` (the
    policy on, starting on ``auto["start"]``, default the first hold preference; ``auto``'s
    other keys go to the agent's ``[profile_auto]`` table). ``lockstep``: in simulated
    time (``timeout_s`` of it), else real time."""
    mission, kinds = segment_mission()
    opts = dict(auto or {})
    start = profile
    if profile == "auto":
        start = str(opts.pop("start", AutoProfileConfig(**opts).prefer_hold[0]))
    table = {**opts, "enabled": True} if profile == "auto" else {}
    demo: Demo | LockstepDemo
    if lockstep:
        demo = start_lockstep(start, floor, seed, models_dir, max_speed_m_s=FAST_M_S + 0.1,
                              profile_auto=table, drag_per_s=EVAL_DRAG_PER_S)
    else:
        demo = start_demo(start, floor=floor, station=False, viser=False,
                          models_dir=models_dir, seed=seed, data_dir=Path("data/eval"),
                          max_speed_m_s=FAST_M_S + 0.1, profile_auto=table,
                          drag_per_s=EVAL_DRAG_PER_S)
    agent = demo.agent
    clock = agent.stack.clock  # the sampler and the polling run on the flight's clock
    samples: list[_Sample] = []
    stop = threading.Event()
    t_takeoff = [math.nan]
    captures: list[Capture] = []
    truth: list[tuple[float, float, float, float]] = []  # vehicle t, vn, ve, yaw
    offsets: list[float] = []  # vehicle time - clock time at each sample, s
    if isinstance(demo, LockstepDemo):  # the modelled processing time is known
        def on_step(tr: TrueState) -> None:
            truth.append((tr.t, tr.velocity[0], tr.velocity[1], tr.yaw))

        def on_down(up: DownUpdate, now: float) -> None:
            ex = agent.missions.executor
            if up.valid and ex is not None and ex.step >= 0:
                captures.append(Capture(now - PROCESSING_S["down"], up.window_s, up.vx,
                                        up.vy, ex.step, 1.0 / agent.profile.update_rate_hz))

        demo.vehicle.on_step(on_step)
        agent.on_down(on_down)

    def sample() -> None:
        mount = agent.config.mount
        while not clock.wait(stop, 1.0 / SAMPLE_HZ):
            ex = agent.missions.executor
            st = demo.world.query()
            if ex is None or ex.step < 0:
                continue
            if math.isnan(t_takeoff[0]):
                t_takeoff[0] = float(st["t"])
            offsets.append(float(st["t"]) - clock.now())
            up, prof = agent.last_down, agent.profile
            period = 1.0 / prof.update_rate_hz
            err = math.nan
            fresh = clock.now() - agent.last_down_t < STALE_PERIODS * period
            if up is not None and up.valid and fresh:
                ax, ay = _array_velocity(st["velocity"][0], st["velocity"][1], st["yaw"], mount)
                err = math.hypot(up.vx - ax, up.vy - ay)
            samples.append(_Sample(float(st["t"]), ex.step, prof.name, prof.update_rate_hz,
                                   math.hypot(st["velocity"][0], st["velocity"][1]), err,
                                   agent.counters.values.get("down_late", 0)))

    sampler = Background("eval-sampler", sample, clock=clock)
    try:
        if profile == "auto":
            agent.missions.upload(mission["name"], mission)
        else:  # the speed rule waived (module doc): validated against the fastest profile
            v_max = max(load_profile(p).down.v_max_m_s for p in ("40hz", "50hz"))
            agent.missions.mission = mission_from_dict(mission, mission["name"], v_max)
            agent.missions.mission_id = mission["name"]
        sampler.start()
        agent.missions.start()
        ex = agent.missions.executor
        assert ex is not None
        deadline = clock.now() + timeout_s
        while ex.state in ("running", "paused") and clock.now() < deadline:
            clock.sleep(0.1)
        if ex.state in ("running", "paused"):
            ex.abort("evaluation timeout")
            ex.wait(30)
        state = ex.state
        stop.set()
        sampler.stop(5)
        summary = demo.world.summary()
        load = math.nan if lockstep else os.getloadavg()[0]
        track = demo.world.track(-math.inf)
        events = [e for e in agent.events if e.source == "profile" and e.text.startswith("auto ")]
    finally:
        stop.set()
        demo.close()
    if truth and offsets:
        capture_errors(captures, np.asarray(truth, dtype=float), agent.config.mount,
                       float(np.median(offsets)))
    run = _summarise(profile, floor, seed, state, summary, track, samples, kinds, events,
                     t_takeoff[0], captures)
    run.load_avg = load
    return run


def _segment_seconds() -> dict[str, float]:
    """Each segment kind's planned time in :func:`segment_mission`, s."""
    mission, kinds = segment_mission()
    out: dict[str, float] = {}
    for step, kind in zip(mission["steps"], kinds, strict=True):
        if kind:
            out[kind] = out.get(kind, 0.0) + float(step["duration_s"])
    return out


def _unflown(samples: list[_Sample], kinds: list[str]) -> list[int]:
    """The velocity steps whose true speed never reached :data:`FLOWN_FRACTION` of the
    commanded speed."""
    peak: dict[int, float] = {}
    for s in samples:
        if 0 <= s.step < len(kinds) and SEGMENT_SPEEDS_M_S.get(kinds[s.step], 0.0) > 0:
            peak[s.step] = max(peak.get(s.step, 0.0), s.speed_m_s)
    return sorted(st for st, v in peak.items()
                  if v < FLOWN_FRACTION * SEGMENT_SPEEDS_M_S[kinds[st]])


def _summarise(profile: str, floor: str, seed: int, state: str, summary: dict[str, float],
               track: np.ndarray, samples: list[_Sample], kinds: list[str], events: list[Any],
               t0: float, captures: list[Capture]) -> SegmentRun:
    """The run's statistics. Velocity steps not flown (:func:`_unflown`) count in no error;
    the whole mission's errors weigh each segment's by its planned time, so a run whose legs
    were all flown gets the plain time mean, and one that lost a leg is not scored on fewer
    fast seconds (NaN when a segment lost every leg)."""
    unflown = _unflown(samples, kinds)
    flown = [s for s in samples if 0 <= s.step < len(kinds) and kinds[s.step]
             and s.step not in unflown]
    caught = [c for c in captures if c.step < len(kinds) and kinds[c.step]
              and c.step not in unflown]
    run = SegmentRun(profile, floor, seed, state, int(summary["collisions"]),
                     float(summary["min_clearance_m"]), math.nan, unflown_steps=unflown)
    for kind in SEGMENT_KINDS:
        seg = [s for s in flown if kinds[s.step] == kind]
        lost = sum(kinds[st] == kind for st in unflown)
        if not seg:
            if lost:
                run.segments.append(SegmentStats(kind, math.nan, math.nan, 0, 1.0, 0.0, 0,
                                                 legs_unflown=lost))
            continue
        e = np.array([s.error_m_s for s in seg if math.isfinite(s.error_m_s)])
        late = 0
        for step in sorted({s.step for s in seg}):
            lates = [s.late for s in seg if s.step == step]
            late += lates[-1] - lates[0]
        names = [s.profile for s in seg]
        stats = SegmentStats(
            kind, float(e.mean()) if e.size else math.nan,
            float(np.percentile(e, 95)) if e.size else math.nan, len(seg),
            1.0 - e.size / len(seg), float(np.mean([s.speed_m_s for s in seg])), late,
            profiles={n: names.count(n) / len(names) for n in sorted(set(names))},
            capture_error_m_s=_time_mean([c for c in caught if kinds[c.step] == kind]),
            legs_unflown=lost)
        if kind == "hover":
            devs = []
            for step in sorted({s.step for s in seg}):
                ts = [s.t for s in seg if s.step == step]
                rows = track[(track[:, 0] >= ts[0] + HOLD_SETTLE_S) & (track[:, 0] <= ts[-1])]
                if len(rows) > 2:
                    devs.extend(np.linalg.norm(rows[:, 1:3] - rows[0, 1:3], axis=1))
            stats.hold_deviation_m = float(np.median(devs)) if devs else math.nan
        run.segments.append(stats)
    seconds = _segment_seconds()
    run.flow_error_m_s = _weighted([(s.flow_error_m_s, seconds[s.kind]) for s in run.segments])
    run.capture_error_m_s = _weighted([(s.capture_error_m_s, seconds[s.kind])
                                       for s in run.segments])
    prev = None
    for s in samples:
        if prev is not None and s.profile != prev.profile:
            run.switch_times_s.append(s.t - t0)
        prev = s
    run.switches = [e.text for e in events]
    if "closest_north_m" in summary:
        run.closest = (f"({summary['closest_north_m']:.2f}, {summary['closest_east_m']:.2f}) "
                       f"at t={summary['closest_t_s'] - t0:.1f} s")
    gaps = np.diff(run.switch_times_s)
    run.min_switch_gap_s = float(gaps.min()) if gaps.size else math.inf
    run.timeline = [(s.t - t0, s.rate_hz, s.speed_m_s, s.error_m_s) for s in samples]
    run.capture_timeline = [(c.t_vehicle - t0, c.error_m_s) for c in captures]
    return run


def _time_mean(captures: list[Capture]) -> float:
    """Mean error of ``captures``, each weighted by its update period: an average over the
    flight's time, not over the updates, so a profile is not weighed by its update rate."""
    ok = [c for c in captures if math.isfinite(c.error_m_s)]
    w = sum(c.period_s for c in ok)
    return sum(c.error_m_s * c.period_s for c in ok) / w if w > 0 else math.nan


def _weighted(pairs: list[tuple[float, float]]) -> float:
    """Σ w·x / Σ w over (x, w); NaN when any x is NaN (a segment with no error) or none."""
    if not pairs or not all(math.isfinite(x) for x, _ in pairs):
        return math.nan
    return sum(x * w for x, w in pairs) / sum(w for _, w in pairs)


def _mean(xs: list[float]) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.mean(xs)) if xs else math.nan


def segment_table(runs: list[SegmentRun]) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """floor -> kind (segment kinds and "mission") -> profile -> seed means of flow error
    (m/s), hold deviation (m), late updates, no-flow fraction, collisions, switches, runs;
    the legs not flown (summed over the seeds)."""
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for floor in sorted({r.floor for r in runs}):
        per: dict[str, dict[str, dict[str, float]]] = {}
        for prof in sorted({r.profile for r in runs}, key=_profile_order):
            rs = [r for r in runs if r.floor == floor and r.profile == prof]
            if not rs:
                continue
            for kind in SEGMENT_KINDS:
                segs = [s for r in rs if (s := r.segment(kind)) is not None]
                per.setdefault(kind, {})[prof] = {
                    "flow_error_m_s": _mean([s.flow_error_m_s for s in segs]),
                    "capture_error_m_s": _mean([s.capture_error_m_s for s in segs]),
                    "hold_deviation_m": _mean([s.hold_deviation_m for s in segs]),
                    "late_updates": _mean([float(s.late_updates) for s in segs]),
                    "no_flow_fraction": _mean([s.no_flow_fraction for s in segs]),
                    "speed_m_s": _mean([s.speed_m_s for s in segs]),
                    "legs_unflown": float(sum(s.legs_unflown for s in segs)),
                    "runs": float(len(segs))}
            per.setdefault("mission", {})[prof] = {
                "flow_error_m_s": _mean([r.flow_error_m_s for r in rs]),
                "capture_error_m_s": _mean([r.capture_error_m_s for r in rs]),
                "collisions": float(sum(r.collisions for r in rs)),
                "finished": float(sum(r.state == "finished" for r in rs)),
                "switches": _mean([float(len(r.switch_times_s)) for r in rs]),
                "min_switch_gap_s": min((r.min_switch_gap_s for r in rs), default=math.inf),
                "load_avg": _mean([r.load_avg for r in rs]),
                "runs": float(len(rs))}
        out[floor] = per
    return out


def _profile_order(name: str) -> tuple[int, float]:
    return (1, 0.0) if name == "auto" else (0, float(name.removesuffix("hz") or 0))


METRICS = {"capture_error_m_s": "at capture", "flow_error_m_s": "now"}
"""The two flow errors of :func:`segment_table` (module doc) and their names."""


def flies(profile: str, kind: str) -> bool:
    """Whether a fixed ``profile`` may fly segment ``kind`` (``"mission"``: every segment)
    under the mission's speed rule (commanded speed <= the profile's v_max)."""
    kinds = SEGMENT_KINDS if kind == "mission" else (kind,)
    v_max = load_profile(profile).down.v_max_m_s
    return all(SEGMENT_SPEEDS_M_S[k] <= v_max for k in kinds)


def bar_check(table: dict[str, dict[str, dict[str, dict[str, float]]]],
              tolerance: float = 0.10, min_gap_s: float = 5.0,
              metrics: tuple[str, ...] = ("capture_error_m_s",)) -> list[str]:
    """The issue's bar, one line per item, each starting with PASS or FAIL: the segments and
    the whole mission on each flow error of ``metrics`` (keys of :data:`METRICS`), then the
    switch rate and the collisions. Auto is compared with the fixed profiles that may fly the
    segment (:func:`flies`); those flown beyond their v_max with the rule waived are named
    beside the verdict, not compared (auto never flies a profile beyond its limits)."""
    lines = []
    for floor, per in table.items():
        for metric in metrics:
            name = METRICS[metric]
            for kind in (*SEGMENT_KINDS, "mission"):
                row = per.get(kind, {})
                errors = {p: v[metric] for p, v in row.items()
                          if p != "auto" and math.isfinite(v[metric])}
                fixed = {p: e for p, e in errors.items() if flies(p, kind)}
                if "auto" not in row or not fixed:
                    continue
                a = row["auto"][metric]
                waived = "".join(f"; {p} {e:.4f} beyond its v_max, not compared"
                                 for p, e in errors.items() if p not in fixed)
                if kind == "mission":
                    worse = [p for p, e in fixed.items() if not (math.isfinite(a) and a < e)]
                    lines.append(f"{'PASS' if not worse else 'FAIL'} {floor} whole mission "
                                 f"({name}): auto {a:.4f} m/s vs "
                                 + ", ".join(f"{p} {e:.4f}" for p, e in fixed.items())
                                 + (f" (not beaten: {', '.join(worse)})" if worse else "")
                                 + waived)
                    continue
                best = min(fixed, key=lambda p: fixed[p])
                ok = math.isfinite(a) and a <= (1 + tolerance) * fixed[best]
                lines.append(f"{'PASS' if ok else 'FAIL'} {floor} {kind} ({name}): auto "
                             f"{a:.4f} m/s vs best fixed {best} {fixed[best]:.4f} m/s (limit "
                             f"+{100 * tolerance:.0f} %){waived}")
        m = per.get("mission", {})
        if "auto" in m:
            gap = m["auto"]["min_switch_gap_s"]
            lines.append(f"{'PASS' if gap >= min_gap_s else 'FAIL'} {floor} switch rate: "
                         f"shortest gap between auto switches {gap:.1f} s (>= {min_gap_s:g} s)")
            col = m["auto"]["collisions"]
            lines.append(f"{'PASS' if col == 0 else 'FAIL'} {floor} collisions with auto: "
                         f"{col:.0f} in {m['auto']['runs']:.0f} runs")
    return lines


def segment_report(runs: list[SegmentRun], out: Path) -> list[str]:
    """Markdown lines of the profile evaluation, and the timeline PNG of the first auto run
    that flew per floor (chosen profile, true speed and flow error over time)."""
    table = segment_table(runs)
    lines = ["## Fixed profiles vs auto (hover, slow cruise, fast cruise)", "",
             f"Mission: `batmobility.evaluate_profiles.segment_mission` (slow {SLOW_M_S} m/s, "
             f"fast {FAST_M_S} m/s); seeds means. Flow error at capture = |each valid "
             "update's velocity - the true velocity averaged over its chirps|, averaged over "
             "time (each update weighted by its period; lockstep runs only); now = |newest "
             f"valid velocity - true velocity| sampled at {SAMPLE_HZ:g} Hz (the estimate's "
             "age counts); both in the array frame. No flow "
             f"= no valid update in the last {STALE_PERIODS:g} frame periods. 15 / 30 Hz fly "
             "the fast cruise with the speed rule waived (their v_max is 1.62 m/s). A cruise "
             f"leg whose true speed stayed below {100 * FLOWN_FRACTION:.0f} % of its command "
             "(avoidance held it back) counts in no error (legs not flown); the whole "
             "mission weighs each segment by its planned time.", ""]
    for floor, per in table.items():
        lines += [f"### Floor: {floor}", "",
                  "| segment | profile | flow error at capture (m/s) | flow error now (m/s) | "
                  "hold dev (m) | late | no flow | true speed (m/s) | legs not flown | runs |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for kind in SEGMENT_KINDS:
            for prof, v in per.get(kind, {}).items():
                lines.append(f"| {kind} | {prof} | {v['capture_error_m_s']:.4f} | "
                             f"{v['flow_error_m_s']:.3f} | "
                             f"{v['hold_deviation_m']:.3f} | {v['late_updates']:.1f} | "
                             f"{100 * v['no_flow_fraction']:.0f} % | {v['speed_m_s']:.2f} | "
                             f"{v['legs_unflown']:.0f} | {v['runs']:.0f} |")
        lines += ["", "| profile | mission flow error at capture / now (m/s) | finished | "
                  "collisions | switches / run | shortest switch gap (s) | load avg |",
                  "|---|---|---|---|---|---|---|"]
        for prof, v in per.get("mission", {}).items():
            lines.append(f"| {prof} | {v['capture_error_m_s']:.4f} / "
                         f"{v['flow_error_m_s']:.3f} | {v['finished']:.0f}/"
                         f"{v['runs']:.0f} | {v['collisions']:.0f} | {v['switches']:.1f} | "
                         f"{v['min_switch_gap_s']:.1f} | {v['load_avg']:.1f} |")
        lines.append("")
        first = next((r for r in runs if r.profile == "auto" and r.floor == floor
                      and r.segments), None)
        if first is not None:
            png = f"auto_timeline_{floor}.png"
            _timeline_png(first, out / png)
            lines += [f"![auto profile over time, {floor}]({png})", "",
                      f"Switches of auto, {floor} seed {first.seed}:", "", "```",
                      *first.switches, "```", ""]
    lines += ["### Bar", "", "On the error at capture; the error now (age counted) beside it:",
              "", *[f"- {b}" for b in bar_check(table, metrics=tuple(METRICS))], ""]
    return lines


def _timeline_png(run: SegmentRun, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tl = np.asarray(run.timeline, dtype=float).reshape(-1, 4)
    fig, axes = plt.subplots(3, 1, figsize=(7, 5.5), sharex=True)
    axes[0].step(tl[:, 0], tl[:, 1], where="post")
    axes[0].set_ylabel("profile (Hz)")
    axes[0].set_yticks([15, 30, 40, 50])
    axes[1].plot(tl[:, 0], tl[:, 2])
    axes[1].axhline(1.62, color="gray", ls=":", label="v_max 15/30 Hz")
    axes[1].set_ylabel("true speed (m/s)")
    axes[1].legend(loc="upper right")
    axes[2].plot(tl[:, 0], tl[:, 3], ".", ms=2, label=f"now (sampled at {SAMPLE_HZ:g} Hz)")
    if run.capture_timeline:
        ct = np.asarray(run.capture_timeline, dtype=float)
        axes[2].plot(ct[:, 0], ct[:, 1], ".", ms=2, label="at capture (each update)")
    axes[2].set_ylabel("flow error (m/s)")
    axes[2].legend(loc="upper right")
    axes[2].set_xlabel("time since take-off (s)")
    axes[0].set_title(f"auto, {run.floor}, seed {run.seed}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
