"""IDEAL radar stand-ins computed from the simulated vehicle's ground truth.

These are not radar models: they exist so a mission can fly end to end before the radar
simulator closes the loop, and every output is labelled ideal. :class:`IdealFlowFeeder`
turns the true body velocity into array-frame velocity (the inverse of the configured mount)
plus the true slant range and calls ``FlowSender.send`` at the profile rate; like the radar's
altimeter it is blind below ``MIN_ALTITUDE_M`` (0.2 m: no valid range, quality 0, as on every
touchdown of a real radar) (optionally with
a velocity bias, to show how bad flow makes the estimator drift; ``paused`` simulates a lost
radar stream). :class:`IdealObstacles` ray-casts walls (line segments in the NE plane) in
the three forward sectors of ARCHITECTURE 4.2 and reports p = 1 where a wall lies within the
obstacle range, else 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from onboard_agent.background import Background
from onboard_agent.dsp.altitude import MIN_ALTITUDE_M
from onboard_agent.flight.avoidance import ObstacleReading
from onboard_agent.flight.flow import FlowMount, FlowSender
from onboard_agent.sectors import SECTORS_DEG
from onboard_agent.sim.px4.vehicle import SimVehicle, TrueState

LABEL = "IDEAL (simulator ground truth, not radar)"


class _Periodic:
    def __init__(self, rate_hz: float, vehicle: SimVehicle) -> None:
        self.rate_hz = rate_hz
        self.vehicle = vehicle
        self.clock = vehicle.clock
        self._loop = Background(type(self).__name__, self._run, clock=self.clock)
        self._stop = self._loop.stopping

    def start(self) -> _Periodic:
        self._loop.start()
        return self

    def stop(self) -> None:
        self._loop.stop()

    def _run(self) -> None:
        while not self.clock.wait(self._stop, 1.0 / self.rate_hz):
            self.tick(self.vehicle.truth())

    def tick(self, truth: TrueState) -> None:
        raise NotImplementedError


class IdealFlowFeeder(_Periodic):
    """Feeds ideal flow (true velocity and range) to a FlowSender at ``rate_hz``."""

    def __init__(self, vehicle: SimVehicle, sender: FlowSender, rate_hz: float,
                 mount: FlowMount | None = None,
                 bias_body_m_s: tuple[float, float] = (0.0, 0.0)) -> None:
        super().__init__(rate_hz, vehicle)
        self.sender = sender
        self.mount = mount or sender.mount
        self.bias = bias_body_m_s
        self.paused = False

    def tick(self, truth: TrueState) -> None:
        if self.paused:
            return
        fwd, right, _ = truth.body_velocity
        vx, vy = self.mount.body_to_array(fwd + self.bias[0], right + self.bias[1])
        r = truth.slant_range_m
        blind = r < MIN_ALTITUDE_M
        self.sender.send(int(truth.t * 1e6), vx, vy, math.nan if blind else r,
                         0 if blind else 255, int(1e6 / self.rate_hz))


@dataclass(frozen=True)
class Wall:
    """A vertical wall between two NE points (m)."""

    a: tuple[float, float]
    b: tuple[float, float]


def room(length_m: float, width_m: float, center: tuple[float, float] = (0.0, 0.0)) -> list[Wall]:
    """Four walls of a ``length_m`` (north) x ``width_m`` (east) room around ``center``."""
    n0, e0 = center[0] - length_m / 2, center[1] - width_m / 2
    n1, e1 = center[0] + length_m / 2, center[1] + width_m / 2
    return [Wall((n0, e0), (n1, e0)), Wall((n1, e0), (n1, e1)),
            Wall((n1, e1), (n0, e1)), Wall((n0, e1), (n0, e0))]


def ray_distance(origin: tuple[float, float], bearing: float, walls: list[Wall]) -> float:
    """Distance (m) along a NE ray at ``bearing`` (rad, clockwise from north) to a wall."""
    on, oe = origin
    dn, de = math.cos(bearing), math.sin(bearing)
    best = math.inf
    for w in walls:
        sn, se = w.b[0] - w.a[0], w.b[1] - w.a[1]
        den = dn * se - de * sn
        if abs(den) < 1e-12:
            continue
        qn, qe = w.a[0] - on, w.a[1] - oe
        t = (qn * se - qe * sn) / den
        u = (qn * de - qe * dn) / den
        if t >= 0 and 0 <= u <= 1:
            best = min(best, t)
    return best


class IdealObstacles(_Periodic):
    """Ideal sector probabilities from walls, delivered to ``sink`` at ``rate_hz``."""

    def __init__(self, vehicle: SimVehicle, walls: list[Wall], sink: Callable[[ObstacleReading],
                 object], rate_hz: float, obstacle_range_m: float = 1.0) -> None:
        super().__init__(rate_hz, vehicle)
        self.walls = walls
        self.sink = sink
        self.range_m = obstacle_range_m

    def reading(self, truth: TrueState) -> ObstacleReading:
        pos = (truth.position[0], truth.position[1])
        probs = []
        for lo, hi in SECTORS_DEG.values():
            n = int(hi - lo)
            near = min(ray_distance(pos, truth.yaw + math.radians(lo + k), self.walls)
                       for k in range(n + 1))
            probs.append(1.0 if near <= self.range_m else 0.0)
        return ObstacleReading(self.clock.now(), probs[0], probs[1], probs[2])

    def tick(self, truth: TrueState) -> None:
        self.sink(self.reading(truth))
