"""Named simulator scenes for ``sim://NAME`` sources and ``batmobility sim --scene NAME``.

Downward scenes are the floor surfaces (``carpet``, ``grass``, ... ``metal``,
``polished_floor``: :data:`onboard_agent.sim.radar.materials.SURFACES`); forward scenes are the
layouts of :data:`onboard_agent.sim.radar.scenes.FRONT_LAYOUTS` (``wall``, ``panel``, ``people``,
``furniture``, ``corridor``, ``open``). Options (URL query or CLI): ``motion`` (sweep, hover,
steps, turns, still), ``seed``, ``seconds`` (trajectory length, default 120), ``altitude`` (m),
``speed`` (fraction of the profile's v_max, default 0.9), ``scatterers`` (ground / panel
points, default 2000), ``material`` (forward panel material), ``near`` (1/0: main obstacle
within 1 m or not). Frames are deterministic for a seed when generated in order.

Plus the ``point`` scene: one far-field point target at boresight (options ``range_m``,
``velocity_m_s``, ``amplitude``, ``noise``, ``seed``), no simulator model behind it.

A :data:`SceneFactory` is a callable ``(radar, role, options) -> FrameGenerator`` where a
:data:`FrameGenerator` maps a frame index to the *physical* cube (complex, (loops, virtual,
samples), ADC-code scale, in the calibrated array numbering of architecture.md 4.1 / 4.2;
board quirks and the cfg's channel compensation are applied by the source,
:class:`onboard_agent.sim.radar.source.SimSource`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial

import numpy as np

from onboard_agent.errors import ConfigError
from onboard_agent.radar.chirp import C, RadarConfig
from onboard_agent.radar.raw import cube_shape
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.adc import sample_impairments
from onboard_agent.sim.radar.fmcw import Pose
from onboard_agent.sim.radar.materials import SURFACES
from onboard_agent.sim.radar.scenes import (
    FRONT_LAYOUTS,
    PANEL_MATERIALS,
    make_down_scene,
    make_front_scene,
)
from onboard_agent.sim.radar.simulator import RadarSim

FrameGenerator = Callable[[int], np.ndarray]
"""Frame index (0-based) -> physical cube (loops, virtual, samples), complex, ADC scale."""
SceneFactory = Callable[[RadarConfig, str, Mapping[str, str]], FrameGenerator]
"""(radar config, role "down" | "front", URL options) -> frame generator."""

DOWN_SCENES: tuple[str, ...] = tuple(SURFACES)
FRONT_SCENES: tuple[str, ...] = FRONT_LAYOUTS
MOTION_NAMES: tuple[str, ...] = (*motion.MOTIONS, "still")


@dataclass(frozen=True)
class SceneOptions:
    motion: str = "sweep"
    seed: int = 0
    seconds: float = 120.0
    altitude: float | None = None
    speed: float = 0.9
    scatterers: int = 2000
    material: str | None = None
    near: bool | None = None

    @staticmethod
    def parse(options: Mapping[str, str]) -> SceneOptions:
        def num(key: str, lo: float, hi: float) -> float | None:
            raw = options.get(key)
            if raw is None:
                return None
            try:
                v = float(raw)
            except ValueError:
                raise ConfigError(f"sim option {key}={raw!r} is not a number") from None
            if not lo <= v <= hi:
                raise ConfigError(f"sim option {key}={v:g} is outside {lo:g}..{hi:g}")
            return v

        m = options.get("motion", "sweep")
        if m not in MOTION_NAMES:
            raise ConfigError(f"sim option motion={m!r}: one of {', '.join(MOTION_NAMES)}")
        mat = options.get("material")
        if mat is not None and mat not in PANEL_MATERIALS:
            raise ConfigError(f"sim option material={mat!r}: one of {', '.join(PANEL_MATERIALS)}")
        near = num("near", 0, 1)
        speed = num("speed", 0.0, 1.0)
        return SceneOptions(
            motion=m,
            seed=int(num("seed", 0, 2**31) or 0),
            seconds=num("seconds", 0.1, 3600.0) or 120.0,
            altitude=num("altitude", motion.ALT_MIN, motion.ALT_MAX),
            speed=0.9 if speed is None else speed,
            scatterers=int(num("scatterers", 50, 20000) or 2000),
            material=mat,
            near=None if near is None else bool(near),
        )


def build_sim(name: str, radar: RadarConfig, role: str, opts: SceneOptions) -> RadarSim:
    """The RadarSim of a named scene (raises ConfigError for an unknown name / role)."""
    rng = np.random.default_rng(opts.seed)
    names = DOWN_SCENES if role == "down" else FRONT_SCENES
    if name not in names:
        raise ConfigError(f"scene {name!r} is not a {role} scene; {role} scenes: "
                          f"{', '.join(names)}")
    mount = motion.MOUNT_DOWN if role == "down" else motion.MOUNT_FRONT
    v_limit = opts.speed * radar.v_max_m_s if role == "down" else opts.speed * 1.2
    alt = opts.altitude if role == "down" else (opts.altitude or float(rng.uniform(0.5, 1.8)))
    if opts.motion == "still":
        traj = motion.constant((0.0, 0.0, 0.0), alt or 1.0, opts.seconds, mount=mount)
    else:
        traj = motion.MOTIONS[opts.motion](rng, opts.seconds, max(v_limit, 1e-3), alt, mount)
    imp = sample_impairments(rng, radar)
    if role == "down":
        p0 = traj.position(np.array([0.0]))[0]
        scene = make_down_scene(name, rng, opts.scatterers, center=(p0[0], p0[1]))
        return RadarSim(radar, scene, traj, imp, rng)
    start = Pose.of(traj, 0.0)
    front = make_front_scene(rng, start, name, opts.material, opts.scatterers / 2000, opts.near)
    return RadarSim(radar, front, traj, imp, rng)


def frame_generator(name: str, radar: RadarConfig, role: str, options: Mapping[str, str]
                    ) -> FrameGenerator:
    """A ``sim://`` FrameGenerator: frame index -> physical cube with noise (ADC scale)."""
    opts = SceneOptions.parse(options)
    sim = build_sim(name, radar, role, opts)
    scale = 2.0 ** (radar.adc_bits - 16)

    def frame(index: int) -> np.ndarray:
        rng = np.random.default_rng([opts.seed, index])
        cube = sim.cube(index)
        noise = rng.standard_normal((*cube.shape, 2)) * sim.impairments.noise_counts
        return (cube + noise[..., 0] + 1j * noise[..., 1]) * scale

    return frame


def factories() -> dict[str, SceneFactory]:
    """Every scene of this module by name: ``point`` and the named simulator scenes."""
    named: dict[str, SceneFactory] = {n: partial(frame_generator, n)
                                      for n in (*DOWN_SCENES, *FRONT_SCENES)}
    return {"point": point_scene, **named}


def point_scene(radar: RadarConfig, role: str, options: Mapping[str, str]) -> FrameGenerator:
    """One far-field point target at boresight: range_m, velocity_m_s (receding > 0)."""
    r0 = _float(options, "range_m", 1.5, 0.05, 50.0)
    v = _float(options, "velocity_m_s", 0.0, -30.0, 30.0)
    amp = _float(options, "amplitude", 2000.0, 0.0, 32767.0)
    noise = _float(options, "noise", 4.0, 0.0, 10000.0)
    seed = int(_float(options, "seed", 0, 0, 2**31))
    loops, _, ns = cube_shape(radar)
    s = radar.slope_mhz_us * 1e12
    f0 = radar.start_freq_ghz * 1e9
    fs = radar.sample_rate_ksps * 1e3
    tc = radar.chirp_period_us * 1e-6
    t_fast = radar.adc_start_us * 1e-6 + np.arange(ns) / fs
    slot = (np.arange(loops)[:, None] * radar.num_tx + np.arange(radar.num_tx)[None, :]) * tc
    slot = np.repeat(slot, radar.num_rx, axis=1)  # (loops, virtual)

    def frame(index: int) -> np.ndarray:
        t_slow = index * radar.frame_period_ms * 1e-3 + slot + radar.idle_us * 1e-6
        tau = 2.0 * (r0 + v * (t_slow[:, :, None] + t_fast[None, None, :])) / C
        phase = 2 * math.pi * (s * tau * t_fast[None, None, :] + f0 * tau) - math.pi * s * tau**2
        x = amp * np.exp(1j * phase)
        if not radar.is_complex:
            x = x.real + 0j
        if noise:
            rng = np.random.default_rng(seed + index)
            x = x + rng.normal(0, noise, x.shape) + 1j * rng.normal(0, noise, x.shape)
        return x

    return frame


def _float(options: Mapping[str, str], key: str, default: float, lo: float, hi: float) -> float:
    raw = options.get(key)
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"sim option {key}={raw!r} is not a number") from None
    if not lo <= value <= hi:
        raise ConfigError(f"sim option {key}={value:g} outside {lo:g}..{hi:g}")
    return value
