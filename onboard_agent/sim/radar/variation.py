"""Physics variation for training data: what the simulator abstracts and a real radar varies.

``batmobility dataset make --physics wide`` draws, per job (one scene and one trajectory),
every quantity of :data:`DOWN_SPANS` (flow) or :data:`FRONT_SPANS` and the radar unit's
spans of :data:`DOWN_SPANS` (collision) from its span (uniform, or log-uniform where ``log``),
from a random stream of its own (``[seed, split, job, PHYSICS_STREAM]``), so the nominal
datasets keep their bytes. Each span says why it is plausible. The held-out conditions of
``batmobility evaluate held-out`` lie outside these spans by construction (0.3 m height,
10 deg floor tilt, channel residuals 3x, 20 clutter objects, texture 3x and angular exponent
0.5x), so they stay an evaluation on physics never trained on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.sim.radar.adc import sample_impairments
from onboard_agent.sim.radar.fmcw import Impairments, Pose
from onboard_agent.sim.radar.materials import OBSTACLE_MATERIALS, SURFACES, Material, jitter
from onboard_agent.sim.radar.motion import SampledTrajectory
from onboard_agent.sim.radar.scenes import (
    DownScene,
    FrontScene,
    body_scatterers,
    make_down_scene,
    make_front_scene,
)
from onboard_agent.sim.radar.surfaces import Plane

PHYSICS = ("nominal", "wide")
"""Values of ``dataset make --physics``."""
PHYSICS_STREAM = 7
"""The last element of the seed sequence of a job's physics draw."""


@dataclass(frozen=True)
class Span:
    """A quantity's training range: uniform in [lo, hi] (log-uniform when ``log``)."""

    lo: float
    hi: float
    log: bool
    why: str

    def draw(self, rng: np.random.Generator) -> float:
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))
        return float(rng.uniform(self.lo, self.hi))


DOWN_SPANS: dict[str, Span] = {
    # floor scattering statistics (factors on the surface's material, on top of nothing else)
    "density": Span(0.4, 1.6, True, "facets per floor sample x: sparse (tiles with grout "
                    "lines, a mat) to dense scatterer populations; nominal 0.75-1.25"),
    "diffuse_db": Span(-6.0, 6.0, False, "diffuse level +-6 dB: published backscatter of "
                       "one floor class spreads ~10 dB at 60-80 GHz; nominal +-3"),
    "diffuse_exp": Span(0.6, 1.6, True, "angular fall-off exponent x: Lambertian-like to "
                        "strongly forward; nominal x0.8-1.25"),
    "gamma": Span(0.5, 1.5, True, "specular (Fresnel) magnitude x: permittivity and "
                  "moisture; nominal x0.8-1.2"),
    "slope": Span(0.6, 1.6, True, "rms facet slope x: the specular/diffuse mix; nominal "
                  "x0.7-1.4"),
    "texture": Span(0.5, 2.0, True, "per-facet log-normal spread x (inhomogeneity); held "
                    "out at 3x"),
    # the floor and what lies on it
    "clutter": Span(0.0, 12.0, False, "small objects on the floor (cables, toys, leaves); "
                    "held out at 20"),
    "clutter_rcs_db": Span(-45.0, -10.0, False, "their RCS, dBsm: coins to shoes; nominal "
                           "-40..-15"),
    "tilt_deg": Span(0.0, 6.0, False, "floor slope: ramps, a sloped lawn; held out at 10"),
    "unevenness_m": Span(0.0, 0.02, False, "rms height of the diffuse facets off the "
                         "plane: bumps, rugs, uneven ground"),
    # the vehicle
    "vibration_um": Span(2.0, 30.0, True, "frame vibration amplitude at the radar: a few "
                         "to tens of micrometres (0.1-2 g at motor frequencies)"),
    "vibration_hz": Span(80.0, 250.0, False, "its frequency: propeller/motor rates of "
                         "small quadrotors"),
    "leakage": Span(0.3, 3.0, True, "TX->RX leakage and airframe returns x: radome, "
                    "mounting, landing gear"),
    "ghost_gain": Span(0.0, 0.8, False, "floor-airframe-floor multipath gain: a bare board "
                       "to a large flat airframe belly; nominal 0.1-0.5"),
    # the radar unit
    "pattern_scale": Span(0.7, 1.4, True, "element pattern exponents x (col, row drawn "
                          "apart): radome and ground plane widen or narrow the beam"),
    "position_error": Span(0.0, 0.05, False, "rms virtual element position error, lambda/2 "
                           "units: direction-dependent phase errors (mutual coupling)"),
    "residual": Span(0.5, 2.0, False, "channel residuals after compensation x (0.5 dB / 4 "
                     "deg rms at 1): a calibration at another temperature; held out at 3"),
    "iq_gain_db": Span(0.0, 0.5, False, "IQ gain imbalance per RX (image rejection >= 25 "
                       "dB)"),
    "iq_phase_deg": Span(0.0, 5.0, False, "IQ quadrature error per RX"),
    "dc_counts": Span(1.0, 30.0, True, "DC offset per RX, ADC counts"),
    "phase_noise_deg": Span(0.0, 2.0, False, "rms LO phase error per chirp after the range "
                            "correlation"),
    "rx_gain_db": Span(-20.0, 10.0, False, "receive gain against the cfg's: RX gain setting "
                       "and front-end gain; scales signal and thermal noise together (the "
                       "SNR moves only by the ADC's rounding and, with strong returns, its "
                       "clipping)"),
    "unit_gain_db": Span(-4.0, 4.0, False, "signal gain alone: antenna efficiency, radome "
                         "loss, unit to unit; nominal +-2"),
    "noise_counts": Span(2.0, 30.0, True, "thermal noise per I/Q at the cfg's RX gain, "
                         "counts (scaled by rx_gain_db): noise figure; nominal 4-14"),
}


FRONT_SPANS: dict[str, Span] = {
    "density": Span(0.4, 1.6, True, "facets per obstacle and floor x: sparse to dense "
                    "scatterers; nominal 0.7-1.3, held out at 0.3"),
    "obstacle_db": Span(-6.0, 6.0, False, "each obstacle's level: paint, moisture, wire "
                        "density, clothing; the materials' own spread beyond the jitter"),
    "shadow_width_deg": Span(10.0, 40.0, False, "azimuth width of a partial occlusion of "
                             "the obstacles (a chair, a plant in front of them), in "
                             "SHADOW_CHANCE of the scenes"),
    "shadow_db": Span(6.0, 20.0, False, "its attenuation"),
    "ceiling_above_m": Span(1.0, 2.0, False, "the ceiling's height above the radar (>= 1 m, "
                            "so the 1 m labels stay true)"),
    "bounce_gain": Span(0.0, 0.8, False, "floor-bounce multipath gain; nominal 0.1-0.5"),
    "leakage": Span(0.1, 1.0, True, "TX->RX leakage and airframe returns (nominal 0.3)"),
}
"""The forward radar's scene spans (collision datasets); its radar unit draws the receiver
and antenna spans of :data:`DOWN_SPANS`."""
SHADOW_CHANCE = 0.3
"""Share of the wide forward scenes with a partial occlusion of the obstacles."""
CEILING_CHANCE = 0.5
"""Share of the wide forward scenes with a ceiling (indoor flight)."""


def _vary(m: Material, rng: np.random.Generator) -> Material:
    s = DOWN_SPANS
    return replace(
        m,
        diffuse_db=m.diffuse_db + s["diffuse_db"].draw(rng),
        diffuse_exp=m.diffuse_exp * s["diffuse_exp"].draw(rng),
        gamma=float(np.clip(m.gamma * s["gamma"].draw(rng), 0.01, 1.0)),
        slope=m.slope * s["slope"].draw(rng),
        texture_db=m.texture_db * s["texture"].draw(rng),
    )


def wide_down_scene(surface: str, rng: np.random.Generator, n_ground: int,
                    center: tuple[float, float]) -> DownScene:
    """A downward scene on ``surface`` with every floor, clutter and airframe quantity of
    :data:`DOWN_SPANS` drawn from ``rng``."""
    s = DOWN_SPANS
    n = max(50, int(n_ground * s["density"].draw(rng)))
    scene = make_down_scene(surface, rng, n, center=center,
                            clutter_objects=int(round(s["clutter"].draw(rng))))
    if len(scene.clutter):
        rcs_db = np.array([s["clutter_rcs_db"].draw(rng) for _ in range(len(scene.clutter))])
        phase = scene.clutter.amp / np.maximum(np.abs(scene.clutter.amp), 1e-30)
        scene.clutter = replace(scene.clutter, amp=np.sqrt(10 ** (rcs_db / 10)) * phase)
    scene.surface = _vary(SURFACES[surface], rng)
    scene.tilt_rad = math.radians(s["tilt_deg"].draw(rng))
    scene.tilt_azimuth_rad = float(rng.uniform(0, 2 * math.pi))
    scene.unevenness_m = s["unevenness_m"].draw(rng)
    scene.body = body_scatterers(rng, s["leakage"].draw(rng))
    scene.ghost_gain = s["ghost_gain"].draw(rng)
    return scene


def wide_front_scene(rng: np.random.Generator, start: Pose) -> FrontScene:
    """A forward scene as :func:`make_front_scene` lays it out, with the quantities of
    :data:`FRONT_SPANS` drawn from ``rng``."""
    s = FRONT_SPANS
    scene = make_front_scene(rng, start, n_scale=s["density"].draw(rng))
    scene.obstacle_gain = tuple(10 ** (s["obstacle_db"].draw(rng) / 20)
                                for _ in scene.obstacles)
    if rng.uniform() < SHADOW_CHANCE:
        scene.shadow = (float(rng.uniform(-math.radians(60), math.radians(20))),
                        math.radians(s["shadow_width_deg"].draw(rng)), s["shadow_db"].draw(rng))
    if rng.uniform() < CEILING_CHANCE:
        z = float(start.position[2]) - s["ceiling_above_m"].draw(rng)  # NED: up is -z
        scene.ceiling = Plane(np.array([0.0, 0.0, z]), np.array([1.0, 0, 0]),
                              np.array([0, 1.0, 0]), jitter(OBSTACLE_MATERIALS["drywall"], rng))
    scene.bounce_gain = s["bounce_gain"].draw(rng)
    scene.body = body_scatterers(rng, s["leakage"].draw(rng))
    return scene


def wide_impairments(rng: np.random.Generator, radar: RadarConfig) -> Impairments:
    """A radar unit with every receiver and antenna quantity of :data:`DOWN_SPANS` drawn.

    The receive gain ``rx_gain_db`` multiplies the signal and the thermal noise alike, as a
    real RX gain setting does (the front end's noise is amplified with the signal); only
    ``unit_gain_db`` and ``noise_counts`` move the SNR. The DC offset is the ADC's and is
    not scaled."""
    s = DOWN_SPANS
    base = sample_impairments(rng, radar, s["residual"].draw(rng))
    nrx = radar.num_rx
    dc = np.array([s["dc_counts"].draw(rng) for _ in range(nrx)]) * np.exp(
        2j * math.pi * rng.uniform(0, 1, nrx))
    iq_g = s["iq_gain_db"].draw(rng) * rng.choice([-1.0, 1.0], nrx)
    iq_p = s["iq_phase_deg"].draw(rng) * rng.choice([-1.0, 1.0], nrx)
    rx_db = s["rx_gain_db"].draw(rng)
    return replace(
        base,
        noise_counts=s["noise_counts"].draw(rng) * 10 ** (rx_db / 20),
        gain_db=rx_db + s["unit_gain_db"].draw(rng),
        iq_gain_db=iq_g,
        iq_phase_deg=iq_p,
        dc_offset=dc,
        phase_noise_deg=s["phase_noise_deg"].draw(rng),
        position_error=rng.normal(0, s["position_error"].draw(rng), (radar.num_virtual, 2)),
        pattern_scale=(s["pattern_scale"].draw(rng), s["pattern_scale"].draw(rng)),
    )


@dataclass(frozen=True)
class Vibrating:
    """``base`` with a sinusoidal translation of the radar: ``amplitude_m`` along the unit
    world vector ``direction`` at ``freq_hz`` (the frame's vibration; labels stay the base
    trajectory's, since the vibration averages out over a FIFO of tens of ms)."""

    base: SampledTrajectory
    amplitude_m: float
    freq_hz: float
    direction: np.ndarray
    phase_rad: float

    def _w(self) -> float:
        return 2 * math.pi * self.freq_hz

    def position(self, t: np.ndarray) -> np.ndarray:
        d = self.amplitude_m * np.sin(self._w() * t + self.phase_rad)
        return self.base.position(t) + d[:, None] * self.direction[None]

    def velocity(self, t: np.ndarray) -> np.ndarray:
        d = self.amplitude_m * self._w() * np.cos(self._w() * t + self.phase_rad)
        return self.base.velocity(t) + d[:, None] * self.direction[None]

    def rotation(self, t: np.ndarray) -> np.ndarray:
        return self.base.rotation(t)


def vibrating(base: SampledTrajectory, rng: np.random.Generator) -> Vibrating:
    """``base`` with a vibration drawn from :data:`DOWN_SPANS` (mostly vertical: the
    quadrotor's thrust axis)."""
    d = rng.normal(0, 1, 3) * np.array([0.5, 0.5, 1.0])
    d /= max(float(np.linalg.norm(d)), 1e-9)
    return Vibrating(base, DOWN_SPANS["vibration_um"].draw(rng) * 1e-6,
                     DOWN_SPANS["vibration_hz"].draw(rng), d, float(rng.uniform(0, 2 * math.pi)))
