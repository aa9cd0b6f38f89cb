"""Forward obstacles: walls and panels (a face plus two end faces of their frame or edge
material), people (moving, with limbs' micro-doppler), furniture (boxes with corner
returns), each yielding its scatterers for a radar pose and the points that label a sector.
Frames as in :mod:`onboard_agent.sim.radar.scenes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from onboard_agent.sim.radar.fmcw import Pose, Scatterers
from onboard_agent.sim.radar.materials import OBSTACLE_MATERIALS, jitter
from onboard_agent.sim.radar.surfaces import Plane, SampledPlane


def iso_points(pos: np.ndarray, rcs: np.ndarray, rng: np.random.Generator) -> Scatterers:
    """Isotropic points of radar cross-section ``rcs`` (m^2) with random phases."""
    amp = np.sqrt(rcs) * np.exp(2j * math.pi * rng.uniform(0, 1, len(rcs)))
    return Scatterers(pos, np.zeros_like(pos), amp)


class Obstacle(Protocol):
    @property
    def material(self) -> str: ...

    def scatterers(self, pose: Pose) -> list[Scatterers]: ...

    def label_points(self, center: np.ndarray, radius: float, t: float) -> np.ndarray: ...


@dataclass
class Panel:
    """A wall or panel (a rectangle of one obstacle material)."""

    plane: Plane
    material: str
    rng: np.random.Generator
    n: int = 400
    uniform: bool = False
    """Facets uniform over the rectangle, drawn once (for small faces; see SampledPlane)."""
    _patch: SampledPlane | None = None

    def scatterers(self, pose: Pose) -> list[Scatterers]:
        if self._patch is None or (not self.uniform
                                   and self._patch.needs_resample(pose.position)):
            self._patch = SampledPlane.sample(self.plane, pose.position, self.n, self.rng,
                                              uniform=self.uniform)
        return list(self._patch.scatterers(pose))

    def label_points(self, center: np.ndarray, radius: float, t: float) -> np.ndarray:
        return self.plane.grid(center, radius)


@dataclass
class Slab:
    """A free-standing wall or panel with a thickness: its broad face (one :class:`Panel` on
    the mid-plane, facing whichever side the radar is on) and its two vertical end faces
    (thickness x height, of the edge or frame material of :data:`PANEL_ENDS`; built by
    :func:`wall`). Without the ends a panel seen edge-on returns nothing, which a real one
    does not."""

    face: Panel
    ends: list[Panel]

    @property
    def material(self) -> str:
        return self.face.material

    def scatterers(self, pose: Pose) -> list[Scatterers]:
        out = self.face.scatterers(pose)
        for e in self.ends:
            out += e.scatterers(pose)
        return out

    def label_points(self, center: np.ndarray, radius: float, t: float) -> np.ndarray:
        return np.vstack([p.label_points(center, radius, t) for p in (self.face, *self.ends)])


@dataclass
class Person:
    """A standing or walking person: facets on a vertical cylinder (radius m, height m),
    moving at ``velocity`` (NED m/s) with a small random sway per facet."""

    base: np.ndarray
    radius: float
    height: float
    velocity: np.ndarray
    rng: np.random.Generator
    n: int = 150
    material: str = "person"
    t_ref: float = 0.0
    _pts: np.ndarray = field(init=False, repr=False)
    _nrm: np.ndarray = field(init=False, repr=False)
    _base_amp: np.ndarray = field(init=False, repr=False)
    _sway: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        phi = self.rng.uniform(0, 2 * math.pi, self.n)
        z = -self.rng.uniform(0.0, self.height, self.n)
        self._nrm = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(self.n)])
        self._pts = np.column_stack([self.base[0] + self.radius * np.cos(phi),
                                     self.base[1] + self.radius * np.sin(phi), z])
        area = 2 * math.pi * self.radius * self.height / self.n
        m = OBSTACLE_MATERIALS[self.material]
        tex = 10 ** (m.texture_db * self.rng.normal(0, 1, self.n) / 20)
        self._base_amp = math.sqrt(area) * tex * np.exp(2j * math.pi * self.rng.uniform(0, 1,
                                                                                      self.n))
        self._sway = self.rng.normal(0, 0.05, (self.n, 3))

    def scatterers(self, pose: Pose) -> list[Scatterers]:
        pts = self._pts + self.velocity * (pose.t - self.t_ref)
        d = pose.position - pts
        r = np.linalg.norm(d, axis=1)
        cos = np.einsum("sk,sk->s", d, self._nrm) / r
        front = cos > 0
        m = OBSTACLE_MATERIALS[self.material]
        amp = self._base_amp[front] * np.sqrt(m.sigma0(cos[front]))
        vel = self.velocity + self._sway[front]
        return [Scatterers(pts[front], vel, amp, pose.t)]

    def label_points(self, center: np.ndarray, radius: float, t: float) -> np.ndarray:
        phi = np.linspace(0, 2 * math.pi, 90, endpoint=False)
        z = -np.arange(0.0, self.height, 0.03)
        pp, zz = np.meshgrid(phi, z)
        x0 = self.base + self.velocity[:2] * (t - self.t_ref)
        pts = np.column_stack([x0[0] + self.radius * np.cos(pp.ravel()),
                               x0[1] + self.radius * np.sin(pp.ravel()), zz.ravel()])
        return pts[np.linalg.norm(pts - center, axis=1) <= radius]


@dataclass
class Furniture:
    """A box (table, cabinet, chair block): 4 sides and a top as panels, plus corner points."""

    center: np.ndarray  # (x, y) of the footprint centre
    size: tuple[float, float, float]  # length, width, height m
    yaw: float
    rng: np.random.Generator
    n: int = 300
    material: str = "furniture"
    faces: list[Panel] = field(init=False)
    corners: Scatterers = field(init=False)

    def __post_init__(self) -> None:
        lx, ly, lz = self.size
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ex, ey, ez = np.array([c, s, 0.0]), np.array([-s, c, 0.0]), np.array([0, 0, 1.0])
        mid = np.array([self.center[0], self.center[1], -lz / 2])
        mat = OBSTACLE_MATERIALS["furniture"]
        k = max(20, self.n // 5)
        self.faces = [
            Panel(Plane(mid + ex * lx / 2, ey, ez, mat, (ly / 2, lz / 2)), "furniture", self.rng,
                  k),
            Panel(Plane(mid - ex * lx / 2, ey, ez, mat, (ly / 2, lz / 2)), "furniture", self.rng,
                  k),
            Panel(Plane(mid + ey * ly / 2, ex, ez, mat, (lx / 2, lz / 2)), "furniture", self.rng,
                  k),
            Panel(Plane(mid - ey * ly / 2, ex, ez, mat, (lx / 2, lz / 2)), "furniture", self.rng,
                  k),
            Panel(Plane(mid - ez * lz / 2, ex, ey, mat, (lx / 2, ly / 2)), "furniture", self.rng,
                  k),
        ]
        corners = np.array([mid + sx * ex * lx / 2 + sy * ey * ly / 2 - ez * lz / 2
                            for sx in (-1, 1) for sy in (-1, 1)])
        self.corners = iso_points(corners, 10 ** self.rng.uniform(-3, -1.5, 4), self.rng)

    def scatterers(self, pose: Pose) -> list[Scatterers]:
        out = [self.corners]
        for f in self.faces:
            out += f.scatterers(pose)
        return out

    def label_points(self, center: np.ndarray, radius: float, t: float) -> np.ndarray:
        pts = [f.label_points(center, radius, t) for f in self.faces]
        return np.vstack(pts) if pts else np.zeros((0, 3))


PANEL_ENDS: dict[str, tuple[str, float, float]] = {
    "drywall": ("drywall", 0.07, 0.15),
    "glass": ("edge", 0.02, 0.05),  # the pane's frame
    "metal": ("edge", 0.002, 0.03),
    "whiteboard": ("edge", 0.015, 0.03),  # its aluminium frame
    "net": ("furniture", 0.03, 0.06),  # the post it hangs from
}
"""Per panel material: the material of its end faces and their thickness range (m)."""


def nominal_thickness(material: str) -> float:
    """The middle of ``material``'s thickness range in :data:`PANEL_ENDS` (m)."""
    _, t0, t1 = PANEL_ENDS[material]
    return (t0 + t1) / 2


def wall(rng: np.random.Generator, material: str, center: np.ndarray, along: np.ndarray,
         width: float, height: float, n: int, thickness: float | None = None) -> Slab:
    """A vertical panel standing on the floor: ``center`` (NE m), ``along`` its horizontal
    unit direction, ``width`` x ``height`` m, ``n`` scatterers on its face and n/8 on each
    end, materials jittered by ``rng``; ``thickness`` m (default: drawn from
    :data:`PANEL_ENDS`)."""
    end_name, t0, t1 = PANEL_ENDS[material]
    t = float(rng.uniform(t0, t1)) if thickness is None else thickness
    mat = jitter(OBSTACLE_MATERIALS[material], rng)
    up = np.array([0, 0, 1.0])
    along = np.asarray(along, float)
    origin = np.array([center[0], center[1], -height / 2])
    face = Panel(Plane(origin, along, up, mat, (width / 2, height / 2)), material, rng, n)
    normal = np.cross(along, up)
    end_mat = jitter(OBSTACLE_MATERIALS[end_name], rng)
    ends = [Panel(Plane(origin + s * along * width / 2, normal, up, end_mat,
                        (t / 2, height / 2)), material, rng, max(16, n // 8), uniform=True)
            for s in (-1.0, 1.0)]
    return Slab(face, ends)
