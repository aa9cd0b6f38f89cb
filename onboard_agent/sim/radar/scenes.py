"""Scenes: what each radar sees, as scatterers per frame, plus the forward obstacle labels.

Downward (:class:`DownScene`): a floor of one surface material (facets + glints,
:mod:`onboard_agent.sim.radar.surfaces`), static clutter on it (small objects: isotropic points a
few cm above the floor), the airframe and TX->RX leakage fixed to the radar (zero doppler,
shortest ranges), multipath ghosts of the floor-airframe-floor double bounce (the image of
each floor point at twice its distance from the radar, moving with twice the radar's range
rate) and an optional partial occlusion (an azimuth sector of the field of view attenuated
10-30 dB, e.g. a landing leg or a battery).

Forward (:class:`FrontScene`): obstacles (walls and panels of drywall, glass, metal,
whiteboard, net; people; furniture) at 0.3-5 m with material- and angle-dependent returns,
the floor seen at grazing angles, floor-bounce images of the obstacles, leakage, and the
per-sector labels of architecture.md 4.2: a sector is "present" when an obstacle surface lies
within ``obstacle_range_m`` (1.0 m) of the radar at an azimuth inside the sector
(left [-45, -15), center [-15, 15], right (15, 45] deg) and an elevation within
``LABEL_ELEVATION_DEG`` (the forward beam's vertical extent).

Frames: world NED (z down, floor z = 0); radar frame (col, row, boresight) as in
:mod:`onboard_agent.sim.radar.fmcw`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from onboard_agent.errors import UserError
from onboard_agent.sectors import SECTOR_NAMES, SECTORS_DEG
from onboard_agent.sim.radar.fmcw import Pose, Scatterers
from onboard_agent.sim.radar.materials import SURFACES, Material, jitter
from onboard_agent.sim.radar.obstacles import (
    Furniture,
    Obstacle,
    Person,
    iso_points,
    nominal_thickness,
    wall,
)
from onboard_agent.sim.radar.surfaces import Plane, SampledPlane

LABEL_ELEVATION_DEG = 30.0
SECTORS: tuple[tuple[str, float, float], ...] = tuple(
    (name, *SECTORS_DEG[name]) for name in SECTOR_NAMES)
"""(name, low deg, high deg) of each sector, from :mod:`onboard_agent.sectors`."""


class Scene(Protocol):
    """Anything that yields the scatterers of a frame for a radar pose."""

    def scatterers(self, pose: Pose) -> list[Scatterers]: ...


def body_scatterers(rng: np.random.Generator, strength: float = 1.0) -> Scatterers:
    """TX->RX leakage (2-6 cm, strong) and 2-4 airframe points (8-25 cm, off boresight),
    fixed in the radar frame."""
    k = int(rng.integers(2, 5))
    u = rng.normal(0, 1, (k, 3))
    u[:, 2] = np.abs(u[:, 2]) * 0.6
    u /= np.linalg.norm(u, axis=1)[:, None]
    r = rng.uniform(0.08, 0.25, k)
    pos = np.vstack([[0.0, 0.0, rng.uniform(0.02, 0.06)], u * r[:, None]])
    rcs = np.concatenate([[10 ** rng.uniform(-12.5, -11.0)], 10 ** rng.uniform(-6.5, -4.5, k)])
    rcs = rcs * strength
    amp = np.sqrt(rcs) * np.exp(2j * math.pi * rng.uniform(0, 1, k + 1))
    return Scatterers(pos, np.zeros_like(pos), amp, body=True)


@dataclass
class Occlusion:
    """Attenuate directions with azimuth (atan2(row, col)) in [phi0, phi0 + width) and
    off-boresight angle above ``theta_min`` (rad) by ``atten_db``."""

    phi0: float
    width: float
    theta_min: float
    atten_db: float

    def gain(self, u: np.ndarray) -> np.ndarray:
        phi = np.mod(np.arctan2(u[:, 1], u[:, 0]) - self.phi0, 2 * math.pi)
        theta = np.arccos(np.clip(u[:, 2], -1, 1))
        hit = (phi < self.width) & (theta > self.theta_min)
        return np.where(hit, 10 ** (-self.atten_db / 20), 1.0)


@dataclass
class DownScene:
    """A floor seen by the downward radar (see the module docstring)."""

    surface: Material
    rng: np.random.Generator
    n_ground: int = 2000
    clutter: Scatterers = field(default_factory=Scatterers.empty)
    body: Scatterers = field(default_factory=lambda: Scatterers.empty(body=True))
    ghost_gain: float = 0.0
    occlusion: Occlusion | None = None
    tilt_rad: float = 0.0
    """Floor slope (rad) through the origin, rising along ``tilt_azimuth_rad`` (NED, from
    +x toward +y); the datasets' floors are level."""
    tilt_azimuth_rad: float = 0.0
    unevenness_m: float = 0.0
    """Rms height (m) of the diffuse facets off the plane (bumps, rugs, uneven ground); the
    glints, the plane's coherent reflection, stay on it. The datasets' floors are flat."""
    _patch: SampledPlane | None = None

    @property
    def plane(self) -> Plane:
        ca, sa = math.cos(self.tilt_rad), math.sin(self.tilt_rad)
        cp, sp = math.cos(self.tilt_azimuth_rad), math.sin(self.tilt_azimuth_rad)
        # z down: a floor rising along the azimuth has -z growing along it
        e1 = np.array([ca * cp, ca * sp, -sa])
        return Plane(np.zeros(3), e1, np.array([-sp, cp, 0.0]), self.surface)

    def resample(self) -> None:
        """Draw a new floor sample at the next frame (e.g. after changing ``n_ground``)."""
        self._patch = None

    def scatterers(self, pose: Pose) -> list[Scatterers]:
        if self._patch is None or self._patch.needs_resample(pose.position):
            patch = SampledPlane.sample(self.plane, pose.position, self.n_ground, self.rng)
            if self.unevenness_m > 0:
                dz = self.rng.normal(0.0, self.unevenness_m, len(patch.pos))
                patch = replace(patch, pos=patch.pos + dz[:, None] * patch.plane.normal[None])
            self._patch = patch
        facets, glints = self._patch.scatterers(pose)
        world = [facets, glints, self.clutter]
        if self.occlusion is not None:
            world = [self._occlude(g, pose) for g in world]
        out = [*world, self.body]
        if self.ghost_gain > 0:
            out += [self._ghost(g, pose) for g in (facets, glints)]
        return out

    def _occlude(self, g: Scatterers, pose: Pose) -> Scatterers:
        if len(g) == 0 or self.occlusion is None:
            return g
        u = pose.to_radar(g.pos)
        u /= np.maximum(np.linalg.norm(u, axis=1), 1e-9)[:, None]  # a point at the antenna: 0
        return Scatterers(g.pos, g.vel, g.amp * self.occlusion.gain(u), g.t_ref, g.body)

    def _ghost(self, g: Scatterers, pose: Pose) -> Scatterers:
        """Floor -> airframe -> floor double bounce: image at 2x the distance, drifting with
        -v_radar (so its range rate is twice the point's)."""
        if len(g) == 0:
            return g
        strong = np.abs(g.amp) >= np.quantile(np.abs(g.amp), 0.8)
        pos = 2 * g.pos[strong] - pose.position
        vel = 2 * g.vel[strong] - pose.velocity
        return Scatterers(pos, vel, self.ghost_gain * g.amp[strong], g.t_ref)


def make_down_scene(surface: str, rng: np.random.Generator, n_ground: int = 2000,
                    vary: bool = True, center: tuple[float, float] = (0.0, 0.0),
                    clutter_objects: int | None = None) -> DownScene:
    """A random downward scene on ``surface`` (a name in SURFACES): jittered material, 0-6
    clutter objects (or ``clutter_objects``) near ``center`` (NED x, y), airframe, ghosts,
    occlusion (30 %)."""
    if surface not in SURFACES:
        raise UserError(f"surface {surface!r}: unknown; known: {', '.join(SURFACES)}")
    mat = jitter(SURFACES[surface], rng) if vary else SURFACES[surface]
    k = int(rng.integers(0, 7)) if vary else 0
    if clutter_objects is not None:
        k = clutter_objects
    cpos = np.column_stack([
        center[0] + rng.uniform(-2.5, 2.5, k), center[1] + rng.uniform(-2.5, 2.5, k),
        -rng.uniform(0.02, 0.4, k),
    ])
    clutter = iso_points(cpos, 10 ** rng.uniform(-4, -1.5, k), rng)
    occ = None
    if vary and rng.uniform() < 0.3:
        occ = Occlusion(rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(30, 120)),
                        math.radians(rng.uniform(10, 45)), rng.uniform(10, 30))
    return DownScene(
        surface=mat,
        rng=rng,
        n_ground=n_ground,
        clutter=clutter,
        body=body_scatterers(rng) if vary else Scatterers.empty(body=True),
        ghost_gain=float(rng.uniform(0.1, 0.5)) if vary else 0.0,
        occlusion=occ,
    )


# ---- forward scenes -------------------------------------------------------------------------
@dataclass
class FrontScene:
    """Obstacles, floor and leakage seen by the forward radar (module docstring)."""

    obstacles: list[Obstacle]
    floor: Material
    rng: np.random.Generator
    body: Scatterers
    n_floor: int = 400
    bounce_gain: float = 0.3
    obstacle_range_m: float = 1.0
    obstacle_gain: tuple[float, ...] = ()
    """Amplitude factor per obstacle (reflectivity beyond its material; empty: all 1)."""
    shadow: tuple[float, float, float] | None = None
    """(azimuth start rad, width rad, attenuation dB) in the radar's horizontal plane: a
    partial occlusion of the obstacles (something low in front of them); labels unchanged."""
    ceiling: Plane | None = None
    """A ceiling (horizontal plane above the radar), seen in the forward sector like the
    floor; not an obstacle."""
    _floor_patch: SampledPlane | None = None
    _ceiling_patch: SampledPlane | None = None

    def scatterers(self, pose: Pose) -> list[Scatterers]:
        out: list[Scatterers] = []
        for i, ob in enumerate(self.obstacles):
            groups = ob.scatterers(pose)
            if i < len(self.obstacle_gain):
                groups = [replace(g, amp=g.amp * self.obstacle_gain[i]) for g in groups]
            out += groups
        if self.shadow is not None:
            out = [self._shade(g, pose) for g in out]
        if self.bounce_gain > 0:
            out += [self.bounce(g) for g in out if len(g)]
        fl = Plane(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), self.floor)
        self._floor_patch = self._ahead(fl, self._floor_patch, pose)
        out += list(self._floor_patch.scatterers(pose))
        if self.ceiling is not None:
            self._ceiling_patch = self._ahead(self.ceiling, self._ceiling_patch, pose)
            out += list(self._ceiling_patch.scatterers(pose))
        out.append(self.body)
        return out

    def _ahead(self, plane: Plane, patch: SampledPlane | None, pose: Pose) -> SampledPlane:
        """``patch``, or a new sample of ``plane`` over the forward 160 deg (0.2-6 m) when
        there is none or the radar has moved too far from it (grazing views)."""
        if patch is not None and not patch.needs_resample(pose.position):
            return patch
        heading = pose.rotation[:, 2].copy()
        heading[2] = 0.0
        heading /= max(float(np.linalg.norm(heading)), 1e-9)
        return SampledPlane.sample(plane, pose.position, self.n_floor, self.rng, n_glint=0,
                                   sector=(heading, math.radians(80), 0.2, 6.0))

    def _shade(self, g: Scatterers, pose: Pose) -> Scatterers:
        if len(g) == 0 or self.shadow is None:
            return g
        a0, width, atten_db = self.shadow
        x = pose.to_radar(g.pos)
        az = np.mod(np.arctan2(x[:, 0], x[:, 2]) - a0, 2 * math.pi)
        gain = np.where(az < width, 10 ** (-atten_db / 20), 1.0)
        return replace(g, amp=g.amp * gain)

    def bounce(self, g: Scatterers) -> Scatterers:
        """Floor-bounce image of obstacle scatterers (mirrored in z = 0)."""
        pos = g.pos * np.array([1.0, 1.0, -1.0])
        vel = g.vel * np.array([1.0, 1.0, -1.0])
        return Scatterers(pos, vel, g.amp * self.bounce_gain, g.t_ref)

    def nearest(self, pose: Pose) -> tuple[list[Obstacle | None], np.ndarray]:
        """Per sector (left, center, right): the nearest obstacle seen in the sector within
        6 m (None if there is none) and its distance (float (3,) m, inf if none). Seen: in
        front of the radar (boresight > 0) and within LABEL_ELEVATION_DEG of its plane."""
        best = np.full(3, math.inf)
        nearest: list[Obstacle | None] = [None] * 3
        for ob in self.obstacles:
            pts = ob.label_points(pose.position, 6.0, pose.t)
            if len(pts) == 0:
                continue
            x = pose.to_radar(pts)
            rng = np.linalg.norm(x, axis=1)
            az = np.degrees(np.arctan2(x[:, 0], x[:, 2]))
            el = np.degrees(np.arctan2(-x[:, 1], np.hypot(x[:, 0], x[:, 2])))
            ok = (x[:, 2] > 0) & (np.abs(el) <= LABEL_ELEVATION_DEG)
            for k, (_, lo, hi) in enumerate(SECTORS):
                if k == 0:
                    ins = (az >= lo) & (az < hi)
                elif k == 1:
                    ins = (az >= lo) & (az <= hi)
                else:
                    ins = (az > lo) & (az <= hi)
                sel = ok & ins
                if sel.any() and float(rng[sel].min()) < best[k]:
                    best[k] = float(rng[sel].min())
                    nearest[k] = ob
        return nearest, best

    def labels(self, pose: Pose) -> tuple[np.ndarray, list[str], np.ndarray]:
        """Per sector (left, center, right): obstacle present (bool (3,): the nearest one is
        within ``obstacle_range_m``), the material of the nearest obstacle seen in the sector
        within 6 m ("none" if there is none) and its distance (float (3,) m, inf if none)."""
        nearest, best = self.nearest(pose)
        mats = [ob.material if ob is not None else "none" for ob in nearest]
        return best <= self.obstacle_range_m, mats, best


PANEL_MATERIALS: tuple[str, ...] = ("drywall", "glass", "metal", "whiteboard", "net")
FRONT_LAYOUTS: tuple[str, ...] = ("wall", "panel", "people", "furniture", "corridor", "open")


def make_front_scene(rng: np.random.Generator, start: Pose, layout: str | None = None,
                     material: str | None = None, n_scale: float = 1.0,
                     near: bool | None = None) -> FrontScene:
    """A random forward scene laid out relative to the radar's start pose.

    ``layout`` one of FRONT_LAYOUTS (random by default); ``material`` forces the panel
    material; ``near`` places the main obstacle within (True) or beyond (False) 1 m (random, 65 %
    near, by default: about half of the crops are then obstacle crops).
    """
    layout = layout or str(rng.choice(FRONT_LAYOUTS))
    if layout not in FRONT_LAYOUTS:
        raise UserError(f"layout {layout!r}: unknown; known: {', '.join(FRONT_LAYOUTS)}")
    p0 = start.position
    fwd = start.rotation[:, 2].copy()
    fwd[2] = 0
    fwd /= np.linalg.norm(fwd)
    right = np.array([-fwd[1], fwd[0], 0.0])
    near = bool(rng.uniform() < 0.65) if near is None else near

    def dist() -> float:
        return float(rng.uniform(0.3, 1.0) if near else rng.uniform(1.05, 5.0))

    def at(r: float, az: float) -> np.ndarray:
        return p0 + r * (math.cos(az) * fwd + math.sin(az) * right)

    def n(k: int) -> int:
        return max(16, int(k * n_scale))

    obs: list[Obstacle] = []
    mat = material or str(rng.choice(PANEL_MATERIALS))
    if layout == "wall":
        ang = rng.uniform(-1.2, 1.2)
        c = at(dist(), rng.uniform(-0.3, 0.3))
        along = math.cos(ang) * right + math.sin(ang) * fwd
        obs.append(wall(rng, mat, c, along, rng.uniform(1.0, 6.0), rng.uniform(2.0, 3.0),
                         n(500)))
    elif layout == "panel":
        for _ in range(int(rng.integers(1, 3))):
            c = at(dist(), rng.uniform(-0.9, 0.9))
            ang = rng.uniform(-math.pi / 2, math.pi / 2)  # edge-on included
            along = math.cos(ang) * right + math.sin(ang) * fwd
            obs.append(wall(rng, str(rng.choice(PANEL_MATERIALS)) if material is None else mat,
                             c, along, rng.uniform(0.4, 1.2), rng.uniform(0.8, 2.0), n(250)))
    elif layout == "people":
        for _ in range(int(rng.integers(1, 4))):
            c = at(dist(), rng.uniform(-0.9, 0.9))
            v = rng.normal(0, 0.5, 3) * np.array([1, 1, 0])
            obs.append(Person(c[:2], rng.uniform(0.15, 0.25), rng.uniform(1.5, 1.9), v, rng,
                              n(150), t_ref=start.t))
    elif layout == "furniture":
        for _ in range(int(rng.integers(1, 4))):
            c = at(dist() + 0.3, rng.uniform(-0.9, 0.9))
            size = (rng.uniform(0.4, 1.5), rng.uniform(0.4, 1.0), rng.uniform(0.5, 1.9))
            obs.append(Furniture(c[:2], size, rng.uniform(-math.pi, math.pi), rng, n(300)))
    elif layout == "corridor":
        half = rng.uniform(0.5, 1.5) if not near else rng.uniform(0.3, 0.9)
        for side in (-1, 1):
            c = p0 + side * half * right + 3.0 * fwd
            obs.append(wall(rng, mat, c, fwd, 8.0, 2.5, n(400)))
        if rng.uniform() < 0.5:
            obs.append(wall(rng, mat, at(rng.uniform(2.0, 5.0), 0.0), right, 2 * half, 2.5,
                             n(200)))
    # far background (beyond 1 m) in most scenes
    if layout == "open" or rng.uniform() < 0.6:
        c = at(rng.uniform(3.5, 6.0), rng.uniform(-0.5, 0.5))
        obs.append(wall(rng, "drywall", c, right, 8.0, 3.0, n(300)))
    floor = jitter(SURFACES[str(rng.choice(list(SURFACES)))], rng)
    return FrontScene(obs, floor, rng, body_scatterers(rng, 0.3), n(400),
                      float(rng.uniform(0.1, 0.5)))


def walls_scene(walls: list[tuple[str, tuple[float, float], tuple[float, float]]],
                rng: np.random.Generator, floor: str = "carpet", height_m: float = 2.5,
                points_per_m: float = 40.0) -> FrontScene:
    """A fixed forward scene of vertical walls ``(material, NE start, NE end)`` on ``floor``
    (e.g. the demo arena), each of :func:`nominal_thickness` centred on its segment;
    ``points_per_m`` scatterers per metre of wall."""
    obstacles: list[Obstacle] = []
    for material, a, b in walls:
        pa, pb = np.array([a[0], a[1], 0.0]), np.array([b[0], b[1], 0.0])
        length = float(np.linalg.norm(pb - pa))
        along = (pb - pa) / max(length, 1e-9)
        n = max(24, int(points_per_m * length))
        obstacles.append(wall(rng, material, (pa + pb) / 2, along, length, height_m, n,
                              nominal_thickness(material)))
    return FrontScene(obstacles, jitter(SURFACES[floor], rng), rng, body_scatterers(rng, 0.3),
                      200, 0.3)
