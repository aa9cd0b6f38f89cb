"""The simulator as a radar source: ``sim://SCENE`` and the opener of every source URL.

``sim://SCENE?profile=30hz&role=down[&frames=N&realtime=1&<scene options>]`` — a scene of
the registry (:func:`register_scene`; the scenes of :mod:`onboard_agent.sim.radar.catalog` are
registered from the start); every frame goes through the same bytes as hardware (physical
cube -> :meth:`CubeAssembler.to_adc` -> :func:`encode_frame` -> decode).

:func:`open_source` opens ``sim://`` and everything :func:`onboard_agent.radar.source.open_source`
opens (``dca1000://``, ``replay://``): the opener the composition layer hands the agent.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

from onboard_agent.errors import ConfigError
from onboard_agent.radar import source as radar_source
from onboard_agent.radar.cfg import cfg_text
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import Profile
from onboard_agent.radar.raw import encode_frame
from onboard_agent.radar.receiver import RawFrame
from onboard_agent.radar.source import (
    RadarSource,
    int_option,
    pace,
    radar_from_options,
    url_options,
)
from onboard_agent.sim.radar.catalog import FrameGenerator, SceneFactory, factories

_SCENES: dict[str, SceneFactory] = factories()


def register_scene(name: str, factory: SceneFactory) -> None:
    """Make ``sim://<name>`` available."""
    _SCENES[name] = factory


def scene_names() -> list[str]:
    return sorted(_SCENES)


def scene_factory(name: str) -> SceneFactory:
    """The factory registered as ``name``; ConfigError if none."""
    if name not in _SCENES:
        raise ConfigError(f"unknown scene {name!r}; known: {', '.join(sorted(_SCENES))}")
    return _SCENES[name]


class SimSource(RadarSource):
    """Frames from a frame generator, through the hardware byte format."""

    def __init__(
        self,
        generator: FrameGenerator,
        radar: RadarConfig,
        role: str,
        num_frames: int | None = None,
        realtime: bool = False,
        profile: str | None = None,
        url: str = "",
    ) -> None:
        self.generator = generator
        self.radar = radar
        self.cfg_text = cfg_text(radar)
        self.role = role
        self.profile = profile
        self.num_frames = num_frames
        self.realtime = realtime
        self.url = url
        self._asm = CubeAssembler(radar)

    def frame_bytes(self, index: int) -> bytes:
        """Raw LVDS bytes of frame ``index`` (what a DCA1000 emulator streams)."""
        return encode_frame(self._asm.to_adc(self.generator(index)), self.radar)

    def raw_frames(self) -> Iterator[RawFrame]:
        t0 = time.monotonic()
        k = 0
        while self.num_frames is None or k < self.num_frames:
            if self.realtime:
                pace(t0, self.radar, k)
            yield RawFrame(k, self.frame_bytes(k), 0)
            k += 1


def open_sim(url: str, profile: Profile | None = None) -> SimSource:
    """Open a ``sim://`` URL (module docstring); ``profile`` as for
    :func:`onboard_agent.radar.source.open_source`."""
    parts, opts, realtime = url_options(url)
    if parts.scheme != "sim":
        raise ConfigError(f"source {url!r}: not a sim:// URL")
    name = parts.netloc or parts.path.strip("/")
    frames = int_option(opts, "frames", url, None)
    radar, _, role, prof_name = radar_from_options(opts, url, profile)
    try:
        factory = scene_factory(name)
    except ConfigError as exc:
        raise ConfigError(exc.problems, f"source {url!r}") from None
    gen = factory(radar, role, opts)
    return SimSource(gen, radar, role, frames, realtime, prof_name, url)


def open_source(url: str, profile: Profile | None = None) -> RadarSource:
    """Open ``sim://``, ``dca1000://`` or ``replay://``."""
    return radar_source.open_source(url, profile, {"sim": open_sim})
