"""``batmobility evaluate flight``: closed-loop evaluation in the simulated arena.

Every run is the demo's full stack without the station: the simulated PX4 flies on the
agent's radar flow alone. By default in lockstep (:mod:`batmobility.lockstep`: simulated
time, one thread at a time, the same flight for the same seed on any computer); with
``lockstep=False`` (``--realtime``) in real time (:func:`batmobility.demo.start_demo`). The
profile switch always flies in real time (the switch time is the radar's wall-clock
restart); ``auto``'s switches fly in lockstep with a modelled restart
(:data:`batmobility.lockstep.RESTART_S`).

- loiter: take off to 1 m, hold ``hold_s`` seconds, land; deviation of the true position
  from the position at the start of the hold (median, p95), per profile;
- deviation vs update rate (the paper's Fig. 11b analogue), from the loiter runs;
- missions: seeded explore missions in the arena with avoidance: success (mission done and
  landed without a collision), collisions, minimum clearance to any wall surface and, for a
  mission that came within ``EXPLAIN_CLEARANCE_M``, where (the wall) and the avoidance
  decisions of the seconds before (action, blocked sectors, probabilities);
- profile switch mid-flight: hover at one profile, switch, measure the switch time (command to
  first heatmap of the new profile) and the position excursion in the 3 s after the command;
- fixed profiles vs ``auto`` (``segment_seeds`` > 0): the hover / slow / fast cruise mission of
  :mod:`batmobility.evaluate_profiles` per profile (``auto`` among them), floor and seed.

Writes ``report.md``, ``results.json`` and PNG plots to the output folder.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from batmobility.cpu_load import CpuLoad
from batmobility.demo import Demo, arena_walls, start_demo
from batmobility.evaluate_profiles import SegmentRun, segment_flight, segment_report
from batmobility.lockstep import LockstepDemo, start_lockstep
from onboard_agent.jobs import JobRunner, PoolRunner

PAPER = {"loiter_radar_40hz_m": 0.19, "loiter_optical_flow_m": 0.07}
EXPLAIN_CLEARANCE_M = 0.2
"""Missions that come closer than this (m) to a wall get their closest approach explained."""
EXPLAIN_WINDOW_S = 4.0


@dataclass
class LoiterResult:
    profile: str
    median_m: float
    p95_m: float
    max_m: float
    samples: int
    state: str


@dataclass
class MissionResult:
    seed: int
    state: str
    collisions: int
    min_clearance_m: float
    distance_m: float
    closest_wall: str = ""
    """The wall of the closest approach (material and NE segment), when explained."""
    decisions: list[str] = field(default_factory=list)
    """Avoidance decisions in the EXPLAIN_WINDOW_S before the closest approach."""

    @property
    def success(self) -> bool:
        return self.state == "finished" and self.collisions == 0


@dataclass
class SwitchResult:
    from_profile: str
    to_profile: str
    switch_ack_ms: float
    first_heatmap_ms: float
    excursion_m: float


@dataclass
class FlightEvaluation:
    loiter: list[LoiterResult] = field(default_factory=list)
    missions: list[MissionResult] = field(default_factory=list)
    switch: SwitchResult | None = None
    segments: list[SegmentRun] = field(default_factory=list)
    command: str = ""
    """The command line that made it (the report's "Reproduce" line)."""
    lockstep: bool = True
    """Flown in simulated time (the switch in real time regardless; a real-time segment run
    has its ``load_avg``)."""
    cpu_load: int = 0
    """Busy processes beside each real-time flight."""


def open_flight(profile: str, lockstep: bool, seed: int = 0, models_dir: Path | None = None,
                **kw: Any) -> Demo | LockstepDemo:
    """The demo's stack without the station, lockstep or real time (``kw``: the floor, the
    setpoint limit, ``profile_auto`` for real time)."""
    if lockstep:
        return start_lockstep(profile, seed=seed, models_dir=models_dir, **kw)
    return start_demo(profile, station=False, viser=False, models_dir=models_dir, seed=seed,
                      data_dir=Path("data/eval"), **kw)


def fly_mission(demo: Demo | LockstepDemo, mission: dict[str, Any],
                on_step: Callable[[int, float], None] | None, timeout_s: float) -> str:
    """Upload and fly ``mission``; ``on_step(step, vehicle t)`` at each new step; aborted
    (PX4 lands it) after ``timeout_s`` of the flight's clock. Returns the final state."""
    agent = demo.agent
    clock = agent.stack.clock  # polls in the flight's time (lockstep: simulated)
    agent.missions.upload(str(mission["name"]), mission)
    agent.missions.start()
    ex = agent.missions.executor
    assert ex is not None
    last_step = -2
    deadline = clock.now() + timeout_s
    while ex.state in ("running", "paused") and clock.now() < deadline:
        if ex.step != last_step and on_step is not None:
            on_step(ex.step, float(demo.world.query()["t"]))
        last_step = ex.step
        clock.sleep(0.05)
    if ex.state in ("running", "paused"):
        ex.abort("evaluation timeout")
        ex.wait(30)
    return ex.state


def hover_mission(hold_s: float) -> dict[str, Any]:
    return {"name": "loiter", "limits": {"max_speed_m_s": 0.5, "max_altitude_m": 2.0},
            "steps": [{"type": "takeoff", "altitude_m": 1.0},
                      {"type": "hover", "duration_s": hold_s}, {"type": "land"}]}


def loiter(profile: str, hold_s: float = 20.0, models_dir: Path | None = None,
           settle_s: float = 2.0, lockstep: bool = True) -> LoiterResult:
    demo = open_flight(profile, lockstep, models_dir=models_dir)
    window: dict[str, float] = {}

    def on_step(step: int, t: float) -> None:
        if step == 1:
            window["t0"] = t + settle_s
        elif step == 2 and "t0" in window:
            window["t1"] = t

    try:
        state = fly_mission(demo, hover_mission(hold_s + settle_s), on_step, hold_s + 60)
        track = demo.world.track(window.get("t0", math.inf))
    finally:
        demo.close()
    t1 = window.get("t1", math.inf)
    hold = track[track[:, 0] <= t1]
    if len(hold) < 3:
        return LoiterResult(profile, math.nan, math.nan, math.nan, len(hold), state)
    dev = np.linalg.norm(hold[:, 1:3] - hold[0, 1:3], axis=1)
    return LoiterResult(profile, float(np.median(dev)), float(np.percentile(dev, 95)),
                        float(dev.max()), len(hold), state)


def explore_mission(seed: int, duration_s: float = 30.0, models_dir: Path | None = None,
                    lockstep: bool = True) -> MissionResult:
    demo = open_flight("40hz", lockstep, seed, models_dir)
    mission = {"name": f"explore-{seed}", "limits": {"max_speed_m_s": 0.5,
                                                      "max_altitude_m": 2.0},
               "steps": [{"type": "takeoff", "altitude_m": 1.0},
                         {"type": "turn", "angle_deg": float(seed * 47 % 360 - 180)},
                         {"type": "explore", "speed_m_s": 0.4, "duration_s": duration_s},
                         {"type": "land"}]}
    try:
        state = fly_mission(demo, mission, None, duration_s + 90)
        s = demo.world.summary()
        offset = demo.agent.stack.clock.now() - float(demo.world.query()["t"])
        log = list(demo.agent.stack.avoidance.log)
    finally:
        demo.close()
    result = MissionResult(seed, state, int(s["collisions"]), s["min_clearance_m"],
                           s["distance_m"])
    if s["min_clearance_m"] < EXPLAIN_CLEARANCE_M and "closest_t_s" in s:
        p = (s["closest_north_m"], s["closest_east_m"])
        mat, wall = arena_walls()[int(s["closest_wall"])]
        t0 = s["closest_t_s"]
        result.closest_wall = (f"{mat} {wall.a}-{wall.b} at t={t0:.1f} s, vehicle at "
                               f"({p[0]:.2f}, {p[1]:.2f})")
        result.decisions = [
            f"t{d.t - offset - t0:+.2f} s {d.action:15s} blocked="
            f"{''.join(c if b else '-' for c, b in zip('LCR', d.blocked, strict=True))} "
            f"p=({d.probs[0]:.2f}, {d.probs[1]:.2f}, {d.probs[2]:.2f})"
            for d in log if -EXPLAIN_WINDOW_S <= d.t - offset - t0 <= 0.5]
    return result


def profile_switch(src: str = "40hz", dst: str = "50hz", models_dir: Path | None = None
                   ) -> SwitchResult:
    demo = start_demo(src, station=False, viser=False, models_dir=models_dir,
                      data_dir=Path("data/eval"))
    marks: dict[str, float] = {}
    result = SwitchResult(src, dst, math.nan, math.nan, math.nan)

    def on_step(step: int, t: float) -> None:
        if step == 1:
            time.sleep(5.0)  # settle in the hover, then switch while holding
            n0 = len(demo.agent.switch_times_ms)
            marks["t"] = float(demo.world.query()["t"])
            result.switch_ack_ms = demo.agent.switch_profile(dst)
            deadline = time.monotonic() + 5
            while len(demo.agent.switch_times_ms) == n0 and time.monotonic() < deadline:
                time.sleep(0.01)
            if len(demo.agent.switch_times_ms) > n0:
                result.first_heatmap_ms = demo.agent.switch_times_ms[-1]

    try:
        fly_mission(demo, hover_mission(12.0), on_step, 90)
        track = demo.world.track(marks.get("t", math.inf))
    finally:
        demo.close()
    win = track[track[:, 0] <= marks.get("t", math.inf) + 3.0]
    if len(win) > 1:
        result.excursion_m = float(np.linalg.norm(win[:, 1:3] - win[0, 1:3], axis=1).max())
    return result


FLIGHT_CPUS = 2.0
"""CPUs one real-time flight job asks for: the whole stack (simulated world and radars,
agent, PX4 stand-in) on its threads at once; two on this two-core machine, so real-time
flights here run one at a time as they always did, and a cluster runs one per two-CPU
slot."""
LOCKSTEP_CPUS = 1.0
"""CPUs one lockstep flight asks for: its threads run one at a time."""


def flight_job(kind: str, arg: Any, hold_s: float, mission_s: float, models_dir: Path | None,
               lockstep: bool = True, cpu_load: int = 0
               ) -> MissionResult | SwitchResult | LoiterResult | SegmentRun:
    """One flight of the evaluation: ``mission`` (``arg`` = seed), ``switch``, ``loiter``
    (``arg`` = profile) or ``segment`` (``arg`` = (profile, floor, seed)); a segment mission
    that did not get off the ground (e.g. a radar stall at start-up) is flown once more
    (in lockstep it would fly the same again: once). ``cpu_load``: busy processes beside
    a real-time flight (:class:`~batmobility.cpu_load.CpuLoad`)."""
    with CpuLoad(0 if lockstep else cpu_load):
        return _flight_job(kind, arg, hold_s, mission_s, models_dir, lockstep)


def _flight_job(kind: str, arg: Any, hold_s: float, mission_s: float, models_dir: Path | None,
                lockstep: bool) -> MissionResult | SwitchResult | LoiterResult | SegmentRun:
    if kind == "mission":
        return explore_mission(int(arg), mission_s, models_dir, lockstep)
    if kind == "switch":
        return profile_switch(models_dir=models_dir)
    if kind == "segment":
        profile, floor, seed = arg
        run = segment_flight(profile, floor, int(seed), models_dir, lockstep=lockstep)
        if run.segments or lockstep:
            return run
        return segment_flight(profile, floor, int(seed), models_dir, lockstep=lockstep)
    return loiter(str(arg), hold_s, models_dir, lockstep=lockstep)


def evaluate_flight(out: Path, profiles: list[str], missions: int, hold_s: float = 20.0,
                    mission_s: float = 30.0, models_dir: Path | None = None,
                    progress: Callable[[str], None] = print, segment_seeds: int = 0,
                    floors: tuple[str, ...] = ("carpet", "wood"), loiter_runs: bool = True,
                    switch_run: bool = True, command: str = "", runner: JobRunner | None = None,
                    cpus: float | None = None, lockstep: bool = True, cpu_load: int = 0
                    ) -> FlightEvaluation:
    """Every flight one job on ``runner`` (default: one local process, one flight after
    another); the report is rewritten as flights finish, in job order (missions by seed,
    the switch, loiters by rate, segment missions by seed, floor and profile). ``profiles``
    may name ``auto``: it flies the segment mission with the adaptive policy (the loiter runs
    are per fixed profile and skip it).
    ``lockstep``: simulated time (module doc); the flight that stays real time (the switch)
    then runs as a second stage,
    ``flight real-time``. ``cpus`` per flight, default :data:`LOCKSTEP_CPUS` in lockstep,
    :data:`FLIGHT_CPUS` in real time. ``cpu_load``: busy processes beside each real-time
    flight (a loaded companion computer; lockstep flights ignore it)."""
    models_dir = models_dir.resolve() if models_dir is not None else None
    common = (hold_s, mission_s, models_dir, lockstep, cpu_load)
    jobs: list[tuple[Any, ...]] = [("mission", seed, *common) for seed in range(missions)]
    if switch_run:
        jobs.append(("switch", "40hz->50hz", *common))
    jobs += [("loiter", p, *common) for p in (profiles if loiter_runs else []) if p != "auto"]
    jobs += [("segment", (p, floor, seed), *common)
             for seed in range(segment_seeds) for floor in floors for p in profiles]
    done: dict[int, Any] = {}

    def report(i: int, result: Any) -> None:
        done[i] = result
        progress(f"{jobs[i][0]} {jobs[i][1]} done")
        write_report(_evaluation(done, command, lockstep, cpu_load), out)

    def real_time(job: tuple[Any, ...]) -> bool:
        kind, _arg, _hold, _mission, _models, in_lockstep, _load = job
        return kind == "switch" or not in_lockstep

    stages = [("flight", [i for i, j in enumerate(jobs) if not real_time(j)], LOCKSTEP_CPUS),
              ("flight real-time" if lockstep else "flight",
               [i for i, j in enumerate(jobs) if real_time(j)], FLIGHT_CPUS)]
    for stage, index, stage_cpus in stages:
        if not index:
            continue
        stats = (runner or PoolRunner(1)).run(
            stage, flight_job, [jobs[i] for i in index],
            lambda k, result, index=index: report(index[k], result),  # type: ignore[misc]
            cpus=cpus if cpus is not None else stage_cpus)
        for line in stats.summary():
            progress(line)
    return _evaluation(done, command, lockstep, cpu_load)


def _evaluation(done: dict[int, Any], command: str = "", lockstep: bool = True,
                cpu_load: int = 0) -> FlightEvaluation:
    ev = FlightEvaluation(command=command, lockstep=lockstep, cpu_load=cpu_load)
    for i in sorted(done):
        r = done[i]
        if isinstance(r, MissionResult):
            ev.missions.append(r)
        elif isinstance(r, SwitchResult):
            ev.switch = r
        elif isinstance(r, SegmentRun):
            ev.segments.append(r)
        else:
            ev.loiter.append(r)
    return ev


def write_report(ev: FlightEvaluation, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ev.loiter.sort(key=lambda r: float(r.profile.removesuffix("hz")))
    data = {"loiter": [asdict(r) for r in ev.loiter],
            "missions": [{**asdict(m), "success": m.success} for m in ev.missions],
            "switch": asdict(ev.switch) if ev.switch else None, "paper": PAPER,
            "segments": [asdict(r) for r in ev.segments],
            "clock": "lockstep" if ev.lockstep else "realtime", "cpu_load": ev.cpu_load}
    (out / "results.json").write_text(json.dumps(data, indent=2))
    command = ev.command or f"batmobility evaluate flight --out {out}"
    timing = ("lockstep: simulated time; the switch in real time" if ev.lockstep
              else "real time")
    if ev.cpu_load and not ev.lockstep:
        timing += f", {ev.cpu_load} busy processes beside each flight"
    lines = [f"# Closed-loop flight evaluation (simulated arena, {timing})", "",
             f"Reproduce: `{command}`", ""]
    if ev.loiter:
        lines += ["## Loiter (position hold at 1 m on radar flow alone)", "",
                  "| profile | median deviation (m) | p95 (m) | max (m) | mission |",
                  "|---|---|---|---|---|"]
    for r in ev.loiter:
        lines.append(f"| {r.profile} | {r.median_m:.3f} | {r.p95_m:.3f} | {r.max_m:.3f} | "
                     f"{r.state} |")
    if ev.loiter:
        lines += ["", f"Paper: {PAPER['loiter_radar_40hz_m']} m with radar at 40 Hz, "
                  f"{PAPER['loiter_optical_flow_m']} m with an optical-flow sensor in good "
                  "light.", "", "![deviation vs update rate](loiter_vs_rate.png)", ""]
    if ev.missions:
        ok = sum(m.success for m in ev.missions)
        lines += ["## Arena missions (explore with avoidance)", "",
                  f"success {ok}/{len(ev.missions)}, collisions "
                  f"{sum(m.collisions for m in ev.missions)}, minimum clearance "
                  f"{min(m.min_clearance_m for m in ev.missions):.2f} m", "",
                  "| seed | state | collisions | min clearance (m) | distance (m) |",
                  "|---|---|---|---|---|"]
        lines += [f"| {m.seed} | {m.state} | {m.collisions} | {m.min_clearance_m:.2f} | "
                  f"{m.distance_m:.1f} |" for m in ev.missions]
        lines.append("")
        for m in ev.missions:
            if m.closest_wall:
                lines += [f"Seed {m.seed}, {m.min_clearance_m:.2f} m from {m.closest_wall}; "
                          "avoidance decisions before it:", "", "```", *m.decisions, "```", ""]
    if ev.switch:
        s = ev.switch
        lines += ["## Profile switch in hover", "",
                  f"{s.from_profile} -> {s.to_profile}: radar stop/start {s.switch_ack_ms:.0f} ms,"
                  f" first heatmap of the new profile after {s.first_heatmap_ms:.0f} ms, "
                  f"position excursion in the 3 s after the command {s.excursion_m:.3f} m", ""]
    if ev.segments:
        lines += segment_report(ev.segments, out)
    (out / "report.md").write_text("\n".join(lines))
    if ev.loiter:
        rates = [float(r.profile.removesuffix("hz")) for r in ev.loiter]
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot(rates, [r.median_m for r in ev.loiter], "o-", label="median")
        ax.plot(rates, [r.p95_m for r in ev.loiter], "s--", label="p95")
        ax.axhline(PAPER["loiter_radar_40hz_m"], color="gray", ls=":", label="paper radar 40 Hz")
        ax.set_xlabel("flow update rate (Hz)")
        ax.set_ylabel("loiter deviation (m)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "loiter_vs_rate.png", dpi=120)
        plt.close(fig)
    return out / "report.md"

