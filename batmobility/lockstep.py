"""Lockstep flights: the demo's stack on one simulated clock, the same flight every time.

What flies is what the demo flies (:mod:`batmobility.demo`), on a
:class:`~onboard_agent.flight.clock.LockstepClock` instead of the wall clock:

- the demo's simulated PX4 (:func:`~batmobility.demo.demo_vehicle`: vehicle, estimator,
  dynamics, land detector), its MAVLink 2 bytes over an in-memory
  :class:`~onboard_agent.sim.px4.wire.MemoryWire` instead of loopback UDP;
- the demo's arena and radars (:class:`~batmobility.demo.ClosedLoopWorld`: the raw DCA1000
  bytes of each frame rendered from the vehicle's true states at the frame's start and at
  the end of its chirps), with a
  fixed floor density (``floor_points``, by default the demo's starting 400; the demo adapts
  it to its render budget in wall time);
- the agent's pipelines, mission control and flight stack, built by
  :class:`~onboard_agent.runtime.agent.Agent` from the demo's configuration (never started:
  its radar threads are replaced by one thread per radar below); the flight stack's threads
  (MAVLink I/O, setpoints, flow keep-alive, mission, PX4 rates) and the vehicle's run as
  they do in flight, scheduled by the clock one at a time.

Per radar one thread does, in simulated time: at each frame start (every frame period
from the radar's start) take the vehicle's true state; when the frame's chirps are over
(``active_time_ms``) render the frame from the motion between that state and the state
then; :data:`PROCESSING_S` of modelled processing later, assemble it (the
agent's ``CubeAssembler``), run the agent's pipeline on it and hand the update to PX4
(``FlowSender.send``) or to the avoidance (``Avoidance.update``). So the wall time the
computer takes counts for nothing: the same seed flies the same flight on any computer,
under any load, and as fast as the CPU allows.

A profile switch (the agent's ``switch_to``: an operator's, or the adaptive policy's, whose
``profile-auto`` thread runs here on the simulated clock) stops both radar threads, drops
their undelivered frames and starts them again on the new profile :data:`RESTART_S` later,
the switching thread blocked meanwhile as in flight (the agent's
:class:`~onboard_agent.runtime.agent.RadarControl`). Late updates and CPU
headroom do not exist in simulated time: what the policy reads of them stays zero.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from batmobility.demo import (
    FLOOR_POINTS,
    ClosedLoopWorld,
    FlightLog,
    arena_walls,
    demo_agent_config,
    demo_vehicle,
    world_state,
)
from onboard_agent.background import Background
from onboard_agent.flight.clock import LockstepClock
from onboard_agent.flight.stack import FlightStack
from onboard_agent.radar.cube import CubeAssembler, RadarFrame
from onboard_agent.radar.profile import Profile, load_profile
from onboard_agent.radar.receiver import RawFrame
from onboard_agent.runtime.agent import Agent
from onboard_agent.runtime.config import SourcesConfig
from onboard_agent.sim.px4.hil_truth import SIH_DRAG_PER_S
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.px4.wire import MemoryWire

PROCESSING_S = {"down": 0.004, "front": 0.004}
"""Modelled time from a frame's last chirp to its update leaving the pipeline (s), per radar:
the downward latency's median on the gated SITL flights (3.5-3.7 ms, docs/results.md),
rounded up; the forward pipeline is given the same (it only feeds the avoidance)."""
RESTART_S = 0.134
"""Modelled radar stop / reconfigure / start of a profile switch (s): the first frame of the
new profile starts this long after the switch (the demo's 40 -> 50 Hz switch in real time,
docs/results.md: radar stop/start 134 ms). The FIFO starts empty, as in flight."""
SHUTDOWN_S = 30.0
"""Real seconds the threads get to stop after a flight."""


class LockstepWorld:
    """The demo world's bookkeeping (:class:`~batmobility.demo.SimWorld`'s queries) for a
    lockstep flight: true-state log, summary, track."""

    def __init__(self, flight: LockstepDemo) -> None:
        self._flight = flight
        self.log = FlightLog()

    def query(self) -> dict[str, Any]:
        """True state (NED m, m/s, rad), flow messages received by PX4, frame periods."""
        f = self._flight
        return world_state(f.vehicle.truth(), list(f.vehicle.flow_quality_counts),
                           {r: f.profile.radar(r).frame_period_ms for r in ("down", "front")})

    def set_hover_window(self, t0: float, t1: float) -> None:
        self.log.hover_window = (t0, t1)

    def summary(self) -> dict[str, float]:
        return self.log.summary(arena_walls())

    def track(self, since_t: float = -math.inf) -> np.ndarray:
        """True track since vehicle time ``since_t``: rows (t, north, east, down), 20 Hz."""
        rows = [(s.t, *s.position) for s in self.log.track if s.t >= since_t]
        return np.asarray(rows, dtype=float).reshape(-1, 4)


class LockstepDemo:
    """One lockstep flight's stack (module doc): ``start()``, fly through ``agent.missions``
    while the calling thread waits on ``clock``, then ``close()``. The thread that builds it
    is the clock's first member: it must wait through the clock only."""

    def __init__(self, profile: str = "40hz", floor: str = "carpet", seed: int = 0,
                 models_dir: Path | None = None, max_speed_m_s: float = 0.6,
                 front: bool = True, floor_points: int = FLOOR_POINTS,
                 profile_auto: dict[str, Any] | None = None,
                 drag_per_s: float = SIH_DRAG_PER_S) -> None:
        self.profile = load_profile(profile)
        self.clock = LockstepClock()
        self.wire = MemoryWire(self.clock)
        self.vehicle = demo_vehicle(self.profile, self.clock, self.wire, seed, drag_per_s)
        self.world = LockstepWorld(self)
        self.vehicle.on_step(self.world.log.record)
        self._scene = ClosedLoopWorld(self.vehicle.truth, floor, seed, budget_ms=0.0,
                                      floor_points=floor_points)
        roles = ("down", "front") if front else ("down",)  # no front: no avoidance input
        cfg = demo_agent_config(profile, SourcesConfig(down="lockstep://down",
                                                       front="lockstep://front" if front
                                                       else None),
                                "memory:lockstep", models_dir, Path("data/eval"), max_speed_m_s,
                                profile_auto)
        stack = FlightStack(cfg.mavlink, self.profile.update_rate_hz, self.clock,
                            mount=cfg.mount, setpoint_limits=cfg.limits,
                            avoidance=cfg.avoidance, failsafe=cfg.failsafe,
                            connect=self.wire.connection)
        self.agent = Agent(cfg, stack=stack, radars=self)
        self._roles = roles
        self._radars: dict[str, Background] = {}
        self._auto = Background("lockstep-profile-auto", self._run_auto, clock=self.clock)

    def start(self, wait_px4_s: float = 10.0) -> LockstepDemo:
        """The vehicle, the flight stack (waits for PX4, simulated time), then the radars."""
        self.vehicle.start()
        self.agent.stack.start(wait_px4_s)
        self._start()
        self._auto.start()
        return self

    def close(self) -> None:
        """End the lockstep and stop every thread (what the flight measured stays)."""
        self.clock.release()
        self.agent.missions.shutdown()
        ex = self.agent.missions.executor
        if ex is not None:
            ex.wait(SHUTDOWN_S)
        self._auto.stop()
        self.stop_radars()
        self.agent.stack.close()
        self.vehicle.close()

    # ---- the radars (the agent's RadarControl) ------------------------------------------
    def stop_radars(self) -> None:
        """Stop both radars' threads; frames rendered but not yet delivered are dropped."""
        for radar in self._radars.values():
            radar.stop()
        self._radars.clear()

    def start_radars(self, profile: Profile) -> None:
        """A profile switch: the radars take :data:`RESTART_S` of the switching thread's
        time to restart (the rest of the flight runs meanwhile), then frame on ``profile``."""
        self.clock.sleep(RESTART_S)
        self.profile = profile
        self._start()

    def _start(self) -> None:
        for role in self._roles:
            radar = self._radars[role] = Background(f"lockstep-{role}", self._radar, role,
                                                    clock=self.clock)
            radar.start()

    def _run_auto(self) -> None:
        """The agent's ``profile-auto`` thread on the simulated clock."""
        stop, period = self._auto.stopping, self.agent.config.profile_auto.period_s
        while not self.clock.wait(stop, period):
            self.agent.tick_auto()

    def _radar(self, role: str) -> None:
        """Frames of one radar: the vehicle's state taken at a frame's start, the frame
        rendered when its chirps are over (the motion between the two states), delivered
        :data:`PROCESSING_S` later."""
        radar = self.profile.radar(role)
        renderer = self._scene.renderer(role, radar)
        truth = self.vehicle.truth
        asm = CubeAssembler(radar)
        period = radar.frame_period_ms / 1000
        active = radar.active_time_ms / 1000
        deliver = self._down if role == "down" else self._front
        stop = self._radars[role].stopping
        t0, k = self.clock.now(), 0
        chirping: deque[tuple[float, int, TrueState]] = deque()  # (chirps over, index, start)
        pending: deque[tuple[float, RawFrame]] = deque()  # (time it is processed, frame)
        while True:
            t_frame = t0 + k * period
            t_next = min([t_frame, *(q[0][0] for q in (chirping, pending) if q)])
            if self.clock.wait(stop, t_next - self.clock.now()):
                return
            now = self.clock.now()
            if pending and pending[0][0] <= now:
                deliver(asm.frame(pending.popleft()[1]))
            elif chirping and chirping[0][0] <= now:
                t_over, index, start = chirping.popleft()
                raw = renderer.render(start, truth())
                pending.append((t_over + PROCESSING_S[role], RawFrame(index, raw, 0)))
            elif t_frame <= now:
                chirping.append((t_frame + active, k, truth()))
                k += 1

    def _down(self, frame: RadarFrame) -> None:
        """The agent's downward step (``Agent._run_down``) without its wall-clock
        bookkeeping (latency, late updates, events)."""
        agent = self.agent
        agent.counters.inc("down_frames")
        agent.deliver_down(agent.down_pipe.process(frame), int(self.clock.now() * 1e6),
                           self.clock.now())

    def _front(self, frame: RadarFrame) -> None:
        """The agent's forward step (``Agent._run_front``)."""
        agent = self.agent
        assert agent.front_pipe is not None
        agent.counters.inc("front_frames")
        agent.deliver_front(agent.front_pipe.process(frame), self.clock.now())


def start_lockstep(profile: str = "40hz", floor: str = "carpet", seed: int = 0,
                   models_dir: Path | None = None, max_speed_m_s: float = 0.6,
                   front: bool = True, floor_points: int = FLOOR_POINTS,
                   profile_auto: dict[str, Any] | None = None,
                   drag_per_s: float = SIH_DRAG_PER_S) -> LockstepDemo:
    """Build and start a lockstep flight (:class:`LockstepDemo`; ``front`` False: without
    the forward radar, for flights that need no avoidance; ``floor_points``: the floor's
    scatterers, fixed; ``profile_auto``: the agent's ``[profile_auto]`` table;
    ``drag_per_s``: the vehicle's linear drag over mass, 1/s, SIH's by default)."""
    return LockstepDemo(profile, floor, seed, models_dir, max_speed_m_s, front,
                        floor_points, profile_auto, drag_per_s).start()
