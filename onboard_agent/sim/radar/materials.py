"""Scattering statistics of surfaces (floors) and obstacle materials at 60-80 GHz.

Each material has a normalised RCS (m^2 per m^2 of surface) that is the sum of
(docs/simulator.md, Physics model):

- a diffuse part ``sigma_d * cos(theta)^n`` (rough-surface scattering; sigma_d in dB), and
- a geometric-optics (Kirchhoff) specular part ``|Gamma|^2 exp(-tan^2 theta / (2 s^2)) /
  (2 s^2 cos^4 theta)`` with normal-incidence Fresnel magnitude ``Gamma`` and rms slope ``s``:
  small ``s`` concentrates the power at normal incidence (mirror-like), which is why smooth
  floors give a strong return near boresight and weak oblique scattering.

``theta`` is the incidence angle from the surface normal. ``texture_db`` is the std (dB) of a
log-normal per-facet amplitude factor (surface inhomogeneity). The numbers are modelling
choices consistent with the published ranges (Rayleigh criterion at 62 GHz: lambda/8 =
0.6 mm), not measurements; :func:`jitter` varies them per scene for datasets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Material:
    name: str
    klass: str
    diffuse_db: float
    diffuse_exp: float
    gamma: float
    slope: float
    texture_db: float = 2.0

    def sigma0(self, cos_theta: np.ndarray, specular: bool = True) -> np.ndarray:
        """Normalised RCS (m^2/m^2) at incidence cos(theta) (array); ``specular`` False gives
        the diffuse part only."""
        c = np.clip(cos_theta, 1e-3, 1.0)
        diffuse = 10 ** (self.diffuse_db / 10) * c**self.diffuse_exp
        if not specular:
            return diffuse
        t2 = (1.0 - c * c) / (c * c)
        s2 = self.slope**2
        spec = self.gamma**2 * np.exp(-t2 / (2 * s2)) / (2 * s2 * c**4)
        return diffuse + spec

    def specular_fraction(self) -> float:
        """Share of the backscattered power (over the hemisphere) in the specular part."""
        spec = self.gamma**2 * math.pi  # integral of the GO term over the tangent plane
        diff = 10 ** (self.diffuse_db / 10) * 2 * math.pi / (self.diffuse_exp + 2)
        return spec / (spec + diff)


def _m(name: str, klass: str, d: float, n: float, g: float, s: float, tex: float = 2.0
       ) -> Material:
    return Material(name, klass, d, n, g, s, tex)


SURFACES: dict[str, Material] = {m.name: m for m in (
    # rough: strong diffuse scattering, broad (if any) specular lobe
    _m("carpet", "rough", -10.0, 1.5, 0.25, 0.6, 3.0),
    _m("grass", "rough", -8.0, 1.0, 0.2, 0.7, 4.0),
    _m("gravel", "rough", -9.0, 1.2, 0.3, 0.5, 4.0),
    _m("asphalt", "rough", -13.0, 1.5, 0.35, 0.35, 3.0),
    # moderate: weaker diffuse part plus a specular lobe of rms slope 0.1-0.2
    _m("wood", "moderate", -20.0, 2.0, 0.35, 0.15),
    _m("tile", "moderate", -22.0, 2.5, 0.45, 0.1),
    _m("concrete", "moderate", -18.0, 2.0, 0.45, 0.15),
    _m("foam", "moderate", -19.0, 2.0, 0.15, 0.12),
    # smooth: mirror-like, very weak oblique scattering
    _m("whiteboard", "smooth", -31.0, 3.0, 0.5, 0.04, 1.0),
    _m("metal", "smooth", -35.0, 3.0, 1.0, 0.025, 1.0),
    _m("polished_floor", "smooth", -29.0, 3.0, 0.45, 0.05, 1.0),
)}

SURFACE_CLASSES: tuple[str, ...] = ("rough", "moderate", "smooth")

OBSTACLE_MATERIALS: dict[str, Material] = {m.name: m for m in (
    _m("drywall", "obstacle", -14.0, 1.5, 0.4, 0.12),
    _m("glass", "obstacle", -32.0, 3.0, 0.45, 0.02, 1.0),
    _m("metal", "obstacle", -30.0, 3.0, 1.0, 0.02, 1.0),
    _m("whiteboard", "obstacle", -28.0, 3.0, 0.55, 0.04, 1.0),
    # a net: sparse wires, weak and nearly angle-independent, little specular return
    _m("net", "obstacle", -17.0, 0.5, 0.08, 0.3, 5.0),
    _m("furniture", "obstacle", -12.0, 1.5, 0.3, 0.2, 4.0),
    _m("person", "obstacle", -9.0, 1.0, 0.3, 0.3, 4.0),
    # the end of a thin panel or its frame: a strip a few cm wide diffracts over tens of
    # degrees (lambda / width), so it scatters broadly rather than like a mirror
    _m("edge", "obstacle", -8.0, 0.5, 0.2, 0.4, 3.0),
)}


def jitter(m: Material, rng: np.random.Generator) -> Material:
    """The same material with scene-to-scene variation (levels +-3 dB, slope x0.7-1.4)."""
    return replace(
        m,
        diffuse_db=m.diffuse_db + rng.uniform(-3, 3),
        diffuse_exp=m.diffuse_exp * rng.uniform(0.8, 1.25),
        gamma=float(np.clip(m.gamma * rng.uniform(0.8, 1.2), 0.01, 1.0)),
        slope=m.slope * rng.uniform(0.7, 1.4),
        texture_db=m.texture_db * rng.uniform(0.5, 1.5),
    )
