"""Extended surfaces as point scatterers: importance-sampled facets plus specular glints.

A :class:`Plane` (a floor, a wall, a panel) is represented by two populations:

- **facets**, fixed in the world: points drawn around the radar's foot on the plane (a
  mixture of directions uniform over the radar's view and a Gaussian lobe around the specular
  point), each standing for an area ``dA`` so that ``sum sigma0(theta_i) dA_i`` is an
  unbiased estimate of the surface integral. Their RCS is re-evaluated every frame at the
  current incidence angle; their phase and texture are fixed, so speckle evolves with the
  geometry (this is what makes the surface-parallel doppler signature).
- **glints** (only for near-mirror materials, rms slope < ``GLINT_SLOPE``): the coherent
  specular reflection from the Fresnel zone around the specular point. Their offsets from
  the specular point are fixed, so they travel with the radar along the plane (a mirror gives
  no doppler for motion parallel to it) and move with it along the normal.

Points are world-frame NED; ``normal`` points to the side the radar is on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from onboard_agent.sim.radar.fmcw import Pose, Scatterers
from onboard_agent.sim.radar.materials import Material

GLINT_SLOPE = 0.08
THETA_MAX_DEG = 80.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass
class Plane:
    """A rectangle (or, with ``half_size`` None, an infinite plane) of one material.

    ``origin`` (3,) centre; ``e1``, ``e2`` (3,) in-plane unit axes; ``half_size`` (a, b) m
    along them; ``normal`` = e1 x e2 is flipped per query to face the radar.
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    material: Material
    half_size: tuple[float, float] | None = None
    normal: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.e1 = _unit(np.asarray(self.e1, float))
        self.e2 = _unit(np.asarray(self.e2, float))
        self.origin = np.asarray(self.origin, float)
        self.normal = _unit(np.cross(self.e1, self.e2))

    def inside(self, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
        if self.half_size is None:
            return np.ones(len(pts), bool)
        d = pts - self.origin
        a, b = self.half_size
        return (np.abs(d @ self.e1) <= a + margin) & (np.abs(d @ self.e2) <= b + margin)

    def foot(self, p: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """Foot of the perpendicular from p, distance, normal facing p."""
        h = float((p - self.origin) @ self.normal)
        n = self.normal if h >= 0 else -self.normal
        return p - h * self.normal, abs(h), n

    def grid(self, center: np.ndarray, radius: float, step: float = 0.02) -> np.ndarray:
        """Points of the plane on a ``step`` grid within ``radius`` of ``center`` (K,3)."""
        f, h, _ = self.foot(center)
        if h > radius:
            return np.zeros((0, 3))
        r = math.sqrt(radius * radius - h * h)
        k = np.arange(-r, r + step, step)
        a, b = np.meshgrid(k, k)
        keep = a * a + b * b <= r * r
        pts = f + a[keep, None] * self.e1 + b[keep, None] * self.e2
        return pts[self.inside(pts)]


@dataclass
class SampledPlane:
    """The scatterer populations of one plane, sampled around an anchor radar position."""

    plane: Plane
    pos: np.ndarray  # (S,3) facets
    area: np.ndarray  # (S,) m^2 each
    base: np.ndarray  # (S,) complex unit-ish phase * texture
    glint_t: np.ndarray  # (G,2) tangent offsets (units of the radar's distance)
    glint_w: np.ndarray  # (G,) complex: sqrt(sigma / d^2) * phase
    anchor: np.ndarray
    anchor_dist: float

    @staticmethod
    def sample(plane: Plane, anchor: np.ndarray, n: int, rng: np.random.Generator,
               n_glint: int = 24, sector: tuple[np.ndarray, float, float, float] | None = None,
               uniform: bool = False) -> SampledPlane:
        """Draw ``n`` facets (and glints for mirror-like materials) for a radar at ``anchor``.

        ``sector``: (heading (3,) in-plane unit vector, half-angle rad, r_min, r_max m)
        draws facets uniformly over that polar sector of the plane instead (grazing views,
        such as a floor seen by the forward radar). ``uniform`` draws them uniformly over the
        whole rectangle (small faces, such as a panel's end, that the view-centred draw would
        mostly miss).
        """
        m = plane.material
        f, h, _nrm = plane.foot(anchor)
        h = max(h, 0.02)
        if uniform and plane.half_size is not None:
            a, b = plane.half_size
            u = rng.uniform(-1.0, 1.0, (n, 2))
            pts = plane.origin + (a * u[:, :1]) * plane.e1 + (b * u[:, 1:]) * plane.e2
            area = np.full(n, 4 * a * b / n)
        elif sector is not None:
            heading, half, r0, r1 = sector
            side = np.cross(plane.normal, heading)
            rho = rng.uniform(r0, r1, n)
            phi = rng.uniform(-half, half, n)
            pts = f + (rho * np.cos(phi))[:, None] * heading + (rho * np.sin(phi))[:, None] * side
            area = rho * (2 * half) * (r1 - r0) / n
        else:
            smax = math.sin(math.radians(THETA_MAX_DEG))
            lobe = m.slope if m.slope >= GLINT_SLOPE else 0.0
            w_b = min(0.6, max(0.05, m.specular_fraction())) if lobe > 0 else 0.0
            sb = max(lobe, 0.1)
            nb = int(rng.binomial(n, w_b)) if w_b > 0 else 0
            na = n - nb
            rr = smax * np.sqrt(rng.uniform(0, 1, na))
            ph = rng.uniform(0, 2 * math.pi, na)
            u = np.column_stack([rr * np.cos(ph), rr * np.sin(ph)])
            ta = u / np.sqrt(1 - (u * u).sum(1))[:, None]
            tb = rng.normal(0, sb, (nb, 2))
            t = np.vstack([ta, tb])
            t2 = (t * t).sum(1)
            cos4 = 1.0 / (1.0 + t2) ** 2
            pa = np.where(t2 / (1 + t2) < smax**2, cos4 / (math.pi * smax**2), 0.0)
            pb = np.exp(-t2 / (2 * sb * sb)) / (2 * math.pi * sb * sb)
            p = (1 - w_b) * pa + w_b * pb
            pts = f + h * (t[:, :1] * plane.e1 + t[:, 1:] * plane.e2)
            area = h * h / (n * p)
        keep = plane.inside(pts)
        pts, area = pts[keep], area[keep]
        base = 10 ** (m.texture_db * rng.normal(0, 1, len(pts)) / 20) * np.exp(
            2j * math.pi * rng.uniform(0, 1, len(pts))
        )
        base /= math.sqrt(float(np.mean(np.abs(base) ** 2))) if len(base) else 1.0
        if m.slope < GLINT_SLOPE and n_glint > 0:
            gt = rng.normal(0, m.slope, (n_glint, 2))
            # GO specular term / Gaussian proposal density = pi |Gamma|^2 / cos^4 (times d^2)
            c4 = 1.0 / (1.0 + (gt * gt).sum(1)) ** 2
            sig = math.pi * m.gamma**2 / (n_glint * c4)
            gw = np.sqrt(sig) * np.exp(2j * math.pi * rng.uniform(0, 1, n_glint))
        else:
            gt = np.zeros((0, 2))
            gw = np.zeros(0, complex)
        return SampledPlane(plane, pts, area, base, gt, gw, np.asarray(anchor, float), h)

    def needs_resample(self, p: np.ndarray) -> bool:
        """True once the radar has moved far from the anchor (relative to its distance)."""
        _, h, _ = self.plane.foot(p)
        moved = np.linalg.norm((p - self.anchor) - ((p - self.anchor) @ self.plane.normal)
                               * self.plane.normal)
        return bool(moved > 0.3 * self.anchor_dist or abs(h - self.anchor_dist)
                    > 0.3 * self.anchor_dist)

    def scatterers(self, pose: Pose) -> tuple[Scatterers, Scatterers]:
        """(facets, glints) at the pose's time; glints move with the radar along the plane."""
        p = pose.position
        d = p - self.pos
        r = np.linalg.norm(d, axis=1)
        cos = np.abs(d @ self.plane.normal) / np.maximum(r, 1e-9)
        m = self.plane.material
        amp = self.base * np.sqrt(m.sigma0(cos, specular=m.slope >= GLINT_SLOPE) * self.area)
        facets = Scatterers(self.pos, np.zeros_like(self.pos), amp, pose.t)
        if len(self.glint_w) == 0:
            return facets, Scatterers.empty()
        f, h, n = self.plane.foot(p)
        g = f + h * (self.glint_t[:, :1] * self.plane.e1 + self.glint_t[:, 1:] * self.plane.e2)
        ok = self.plane.inside(g)
        v_par = pose.velocity - (pose.velocity @ n) * n
        gl = Scatterers(g[ok], np.tile(v_par, (int(ok.sum()), 1)), self.glint_w[ok] * h,
                        pose.t)
        return facets, gl
