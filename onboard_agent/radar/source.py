"""One radar source interface for hardware, recordings and the simulator.

:func:`open_source` takes a URL-like string:

- ``dca1000://192.168.33.180[:4096]?cli=/dev/ttyUSB0&cfg=radar.cfg`` — a DCA1000EVM (control
  protocol + UDP receiver) and, with ``cli=``, the radar's CLI port (the .cfg is sent and the
  sensor started after RECORD_START). Options: ``cfg=PATH`` or ``profile=NAME&role=down|front``,
  ``board``, ``host`` (local address, default 192.168.33.30), ``config_port`` (local, 4096),
  ``data_port`` (4098), ``delay_us`` (25), ``frames`` (stop after N), ``timeout_s``.
- ``replay://PATH[?realtime=1]`` — a capture folder (architecture.md 4.3), as fast as possible
  unless ``realtime``; or a ROS bag of RadarFrameFull messages (a ROS 1 ``.bag``, a ROS 2 bag
  folder, sqlite3 or MCAP: :mod:`onboard_agent.radar.rosbag`) with ``cfg=PATH`` or
  ``profile=NAME&role=...`` (default: ``<bag>.cfg`` or ``radar.cfg`` beside or inside the
  bag), ``topic=`` (needed when several topics carry RadarFrameFull) and ``role=`` (default:
  down for 12 virtual channels, front otherwise).
- ``sim://SCENE?profile=30hz&role=down[&frames=N&realtime=1&<scene options>]`` — a
  registered simulator scene; every frame goes through the same bytes as hardware
  (physical cube -> :meth:`CubeAssembler.to_adc` -> :func:`encode_frame` -> decode).

Simulator scenes: :func:`register_scene` a :data:`SceneFactory`, a callable
``(radar, role, options) -> FrameGenerator`` where a :data:`FrameGenerator` maps a frame
index to the *physical* cube (complex, (loops, virtual, samples), ADC-code scale, in the
calibrated array numbering of architecture.md 4.1 / 4.2; board quirks and the cfg's channel
compensation are applied by the source). ``sim://`` first looks in the registry, then imports
``onboard_agent.sim.scenes`` once (the simulator's module registers its scenes there). The
built-in ``point`` scene is one far-field point target at boresight (options ``range_m``,
``velocity_m_s``, ``amplitude``, ``noise``, ``seed``).
"""

from __future__ import annotations

import contextlib
import importlib
import math
import queue
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

import numpy as np

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.inputs import read_text
from onboard_agent.radar.capture import CaptureMeta, CaptureReader, CaptureWriter
from onboard_agent.radar.cfg import (
    cfg_text,
    parse_cfg,
    radar_config_from_cfg,
    raw_streaming_problems,
)
from onboard_agent.radar.chirp import C, RadarConfig
from onboard_agent.radar.cube import CubeAssembler, RadarFrame, frame_end_time_s
from onboard_agent.radar.dca1000 import (
    CONFIG_PORT,
    DATA_PORT,
    FPGA_IP,
    HOST_IP,
    Dca1000Control,
    FpgaConfig,
)
from onboard_agent.radar.profile import Profile, load_profile, profile_name
from onboard_agent.radar.raw import cube_shape, encode_frame
from onboard_agent.radar.receiver import Dca1000Receiver, RawFrame
from onboard_agent.radar.sensor import SensorCli

if TYPE_CHECKING:  # rosbags is imported only when a bag is read or written (~0.2 s)
    from onboard_agent.radar.rosbag import BagFormat

FrameGenerator = Callable[[int], np.ndarray]
"""Frame index (0-based) -> physical cube (loops, virtual, samples), complex, ADC scale."""
SceneFactory = Callable[[RadarConfig, str, Mapping[str, str]], FrameGenerator]
"""(radar config, role "down" | "front", URL options) -> frame generator."""

_SCENES: dict[str, SceneFactory] = {}
SCENE_PLUGIN = "onboard_agent.sim.scenes"


def register_scene(name: str, factory: SceneFactory) -> None:
    """Make ``sim://<name>`` available."""
    _SCENES[name] = factory


def scene_names() -> list[str]:
    _load_plugins()
    return sorted(_SCENES)


def scene_factory(name: str) -> SceneFactory:
    """The factory registered as ``name`` (plugins loaded on demand); ConfigError if none."""
    if name not in _SCENES:
        _load_plugins()
    if name not in _SCENES:
        raise ConfigError(f"unknown scene {name!r}; known: {', '.join(sorted(_SCENES))}")
    return _SCENES[name]


def _load_plugins() -> None:
    try:
        importlib.import_module(SCENE_PLUGIN)
    except ModuleNotFoundError as exc:
        if exc.name != SCENE_PLUGIN:
            raise


class RadarSource:
    """Frames from one radar. Subclasses implement :meth:`raw_frames`.

    Attributes: ``radar`` (the RadarConfig the data follow), ``cfg_text`` (the TI .cfg),
    ``role``, ``profile`` (name or None), ``url``.
    """

    radar: RadarConfig
    cfg_text: str
    role: str
    profile: str | None = None
    url: str = ""

    def raw_frames(self) -> Iterator[RawFrame]:
        raise NotImplementedError

    def frames(self) -> Iterator[RadarFrame]:
        """Assembled, calibrated frames (cube assembly of :mod:`onboard_agent.radar.cube`)."""
        asm = CubeAssembler(self.radar)
        for raw in self.raw_frames():
            yield asm.frame(raw)

    def stats(self) -> dict[str, int]:
        return {}

    def frame_count(self) -> int | None:
        """Frames a recording holds (for progress bars); None for live sources."""
        return None

    def io_thread_ids(self) -> list[int]:
        """OS ids of the threads that receive this source's data (the agent raises their
        priority with the pipeline's); none for sources without their own threads."""
        return []

    def close(self) -> None:
        """Release sockets / ports (idempotent)."""

    def __enter__(self) -> RadarSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _pace(t0: float, radar: RadarConfig, index: int) -> None:
    """Sleep until frame ``index`` has ended, counting from monotonic time ``t0``."""
    wait = t0 + frame_end_time_s(radar, index) - time.monotonic()
    if wait > 0:
        time.sleep(wait)


class ReplaySource(RadarSource):
    """A capture folder."""

    def __init__(self, path: Path, realtime: bool = False, url: str = "") -> None:
        self.reader = CaptureReader(path)
        self.radar = self.reader.radar
        self.cfg_text = self.reader.cfg_text
        self.role = self.reader.meta.role
        self.profile = self.reader.meta.profile
        self.realtime = realtime
        self.url = url or f"replay://{path}"

    def raw_frames(self) -> Iterator[RawFrame]:
        t0 = time.monotonic()
        for raw in self.reader.raw_frames():
            if self.realtime:
                _pace(t0, self.radar, raw.index)
            yield raw

    def stats(self) -> dict[str, int]:
        return self.reader.stats.as_dict() if self.reader.meta.iq_layout == "studio-raw" else {}

    def frame_count(self) -> int:
        return -(-self.reader.total_bytes // self.radar.bytes_per_frame)


class BagSource(RadarSource):
    """A ROS bag of RadarFrameFull messages, decoded with a cfg the user gives."""

    def __init__(self, path: Path, radar: RadarConfig, cfg: str, role: str,
                 profile: str | None, topic: str | None = None, realtime: bool = False,
                 url: str = "") -> None:
        self.radar, self.cfg_text, self.role, self.profile = radar, cfg, role, profile
        from onboard_agent.radar.rosbag import BagFrames

        self.realtime = realtime
        self.url = url or f"replay://{path}"
        self.bag = BagFrames(path, radar, topic)

    def raw_frames(self) -> Iterator[RawFrame]:
        t0 = time.monotonic()
        for raw in self.bag:
            if self.realtime:
                _pace(t0, self.radar, raw.index)
            yield raw

    def stats(self) -> dict[str, int]:
        return self.bag.stats.as_dict()

    def frame_count(self) -> int:
        return self.bag.message_count

    def close(self) -> None:
        self.bag.close()


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag`` file, a ROS 2 bag folder (``metadata.yaml``) or an ``.mcap`` file."""
    return (path.suffix in (".bag", ".mcap") and path.is_file()) or (
        path.is_dir() and (path / "metadata.yaml").is_file())


def _bag_source(path: Path, opts: dict[str, str], realtime: bool, url: str) -> BagSource:
    topic = opts.pop("topic", None)
    role_given = "role" in opts
    if "cfg" not in opts and "profile" not in opts:
        near = [path.with_suffix(".cfg"), path.parent / "radar.cfg", path / "radar.cfg"]
        found = next((c for c in near if c.is_file()), None)
        if found is None:
            raise ConfigError(
                f"source {url!r}: RadarFrameFull messages lack startFreq's split into idle and "
                "ramp time, adcStartTime, the chirp TX order and the IQ swap; pass cfg=PATH "
                "(the cfg the driver ran) or profile=NAME&role=down|front"
            )
        opts["cfg"] = str(found)
    from_cfg = "cfg" in opts
    radar, text, role, profile = _radar_from_options(opts, url)
    if from_cfg and not role_given:
        role = "down" if radar.num_virtual == 12 else "front"
    return BagSource(path, radar, text, role, profile, topic, realtime, url)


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
                _pace(t0, self.radar, k)
            yield RawFrame(k, self.frame_bytes(k), 0)
            k += 1


class Dca1000Source(RadarSource):
    """A DCA1000EVM and (optionally) the radar's CLI port.

    Bring-up order (reference 1.5): connect, version, CONFIG_FPGA_GEN, CONFIG_PACKET_DATA,
    start the receiver, RECORD_START, then send the .cfg and ``sensorStart``. Closing sends
    ``sensorStop`` then RECORD_STOP.
    """

    def __init__(
        self,
        radar: RadarConfig,
        cfg: str,
        role: str,
        fpga: tuple[str, int] = (FPGA_IP, CONFIG_PORT),
        host: str = HOST_IP,
        config_port: int = CONFIG_PORT,
        data_port: int = DATA_PORT,
        cli_port: str | None = None,
        delay_us: float = 25.0,
        num_frames: int | None = None,
        timeout_s: float = 2.0,
        profile: str | None = None,
        url: str = "",
    ) -> None:
        self.radar, self.cfg_text, self.role, self.profile = radar, cfg, role, profile
        self.url = url
        self.num_frames = num_frames
        self.timeout_s = timeout_s
        self._sensor: SensorCli | None = None
        self._closed = False
        self._recording = False
        self.receiver = Dca1000Receiver(radar.bytes_per_frame, bind=(host, data_port))
        self.control = Dca1000Control(fpga=fpga, bind=(host, config_port), timeout_s=timeout_s)
        try:
            self.control.open()
            self.version = self.control.bring_up(FpgaConfig(adc_bits=radar.adc_bits), delay_us)
            self.receiver.start()
            self.control.record_start()
            self._recording = True
            if cli_port is not None:
                self._sensor = SensorCli(cli_port)
                self._sensor.configure(cfg, "cfg")
        except BaseException:
            self.close()
            raise

    def raw_frames(self) -> Iterator[RawFrame]:
        k = 0
        while self.num_frames is None or k < self.num_frames:
            try:
                frame = self.receiver.frames.get(timeout=self.timeout_s)
            except queue.Empty:
                raise UserError(
                    f"no radar data for {self.timeout_s:g} s on UDP port "
                    f"{self.receiver.address[1]} ({self.receiver.stats.packets} packets so "
                    "far): is the sensor started and lvdsStreamCfg enabled?"
                ) from None
            if frame is None:
                return
            self.control.poll_async()
            yield frame
            k += 1

    def io_thread_ids(self) -> list[int]:
        tid = self.receiver.native_thread_id
        return [] if tid is None else [tid]

    def stats(self) -> dict[str, int]:
        """Receiver counters plus ``fpga_async_status`` (unsolicited status packets seen)."""
        seen = len(self.control.async_status)
        return {**self.receiver.stats.as_dict(), "fpga_async_status": seen}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._sensor is not None:
            with contextlib.suppress(UserError):  # a radar that is gone needs no stop
                self._sensor.stop()
            self._sensor.close()
        if self._recording:
            with contextlib.suppress(UserError):
                self.control.record_stop()
        self.control.close()
        self.receiver.stop()


# ---- the built-in point-target scene ---------------------------------------------------------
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


register_scene("point", point_scene)


# ---- URL parsing -----------------------------------------------------------------------------
SCHEMES = ("dca1000", "replay", "sim")


RadarChoice = tuple[RadarConfig, str, str, str | None]


def _radar_from_options(opts: dict[str, str], what: str,
                        given: Profile | None = None) -> RadarChoice:
    """-> (radar, cfg text, role, profile name) from cfg= / profile= + role= options; a
    ``given`` Profile object stands in for the profile= name (no file is read)."""
    role = opts.pop("role", "down")
    if role not in ("down", "front"):
        raise ConfigError(f"{what}: role={role!r} must be 'down' or 'front'")
    board = opts.pop("board", None)
    cfg_path = opts.pop("cfg", None)
    profile = opts.pop("profile", None)
    if cfg_path is not None:
        path = Path(cfg_path)
        text = read_text(path, f"{what}: cfg=", ConfigError)
        ti = parse_cfg(text, str(path))
        problems = raw_streaming_problems(ti)
        if problems:
            raise ConfigError(problems, str(path))
        return radar_config_from_cfg(ti, board), text, role, profile
    prof = given if given is not None else load_profile(profile or "30hz")
    radar = prof.radar(role)
    return radar, cfg_text(radar), role, prof.name


def _host_port(netloc: str, default_host: str, default_port: int, what: str) -> tuple[str, int]:
    host, _, port = netloc.partition(":")
    try:
        return host or default_host, int(port) if port else default_port
    except ValueError:
        raise ConfigError(f"{what}: port {port!r} is not a number") from None


def _int_opt(opts: dict[str, str], key: str, what: str, default: int | None) -> int | None:
    raw = opts.pop(key, None)
    if raw is None:
        return default
    try:
        value = int(raw)
    except ValueError:
        raise ConfigError(f"{what}: {key}={raw!r} is not an integer") from None
    if value < 0 or value > 1 << 31:
        raise ConfigError(f"{what}: {key}={value} outside 0..{1 << 31}")
    return value


def url_for_profile(url: str, profile: Profile, role: str) -> str:
    """Set ``profile`` (its name) and ``role`` on a ``sim://`` or ``dca1000://`` URL (other
    schemes as they are); the Profile object itself goes to :func:`open_source`."""
    parts = urlsplit(url)
    if parts.scheme not in ("sim", "dca1000"):
        return url
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    query.pop("cfg", None)
    query.update(profile=profile.name, role=role)
    return urlunsplit(parts._replace(query=urlencode(query)))


def open_source(url: str, profile: Profile | None = None) -> RadarSource:
    """Open ``dca1000://``, ``replay://`` or ``sim://`` (module docstring). ``profile``: the
    Profile object a live source follows (the agent's current one, custom profiles
    included); without it the URL's ``profile=`` name is loaded."""
    given = profile
    parts = urlsplit(url)
    scheme = parts.scheme
    if scheme not in SCHEMES:
        raise ConfigError(
            f"source {url!r}: scheme {scheme or '(none)'!r} is not one of "
            f"{', '.join(s + '://' for s in SCHEMES)}"
        )
    opts = dict(parse_qsl(parts.query, keep_blank_values=True))
    realtime = opts.pop("realtime", "0") not in ("0", "", "false", "no")
    if scheme == "replay":
        path = Path(parts.netloc + parts.path)
        src: RadarSource = (_bag_source(path, opts, realtime, url) if is_bag(path)
                            else ReplaySource(path, realtime=realtime, url=url))
    elif scheme == "sim":
        name = parts.netloc or parts.path.strip("/")
        frames = _int_opt(opts, "frames", url, None)
        radar, _, role, prof_name = _radar_from_options(opts, url, given)
        try:
            factory = scene_factory(name)
        except ConfigError as exc:
            raise ConfigError(exc.problems, f"source {url!r}") from None
        gen = factory(radar, role, opts)
        src = SimSource(gen, radar, role, frames, realtime, prof_name, url)
    else:
        fpga = _host_port(parts.netloc, FPGA_IP, CONFIG_PORT, url)
        frames = _int_opt(opts, "frames", url, None)
        host = opts.pop("host", HOST_IP)
        config_port = _int_opt(opts, "config_port", url, CONFIG_PORT)
        data_port = _int_opt(opts, "data_port", url, DATA_PORT)
        cli = opts.pop("cli", None)
        try:
            delay = float(opts.pop("delay_us", "25"))
            timeout = float(opts.pop("timeout_s", "2"))
        except ValueError:
            raise ConfigError(f"source {url!r}: delay_us / timeout_s must be numbers") from None
        radar, text, role, prof_name = _radar_from_options(opts, url, given)
        assert config_port is not None and data_port is not None
        src = Dca1000Source(
            radar, text, role, fpga, host, config_port, data_port, cli, delay, frames, timeout,
            prof_name, url,
        )
    return src


def record(
    source: RadarSource,
    out: Path,
    max_frames: int | None = None,
    duration_s: float | None = None,
    notes: str = "",
    on_frame: Callable[[RawFrame], None] | None = None,
) -> CaptureWriter:
    """Record ``source`` into capture folder ``out`` until it ends, ``max_frames`` or
    ``duration_s`` of frame time; returns the closed writer (its ``frames`` count)."""
    meta = CaptureMeta.model_validate(
        {"board": source.radar.board, "role": source.role,
         "profile": profile_name(source.profile),
         "notes": notes, "source": source.url}
    )
    writer = CaptureWriter(out, source.cfg_text, meta)
    try:
        for raw in source.raw_frames():
            if duration_s is not None and frame_end_time_s(source.radar, raw.index) > duration_s:
                break
            writer.write(raw.data, raw.zero_filled_bytes > 0)
            if on_frame is not None:
                on_frame(raw)
            if max_frames is not None and writer.frames >= max_frames:
                break
    finally:
        writer.close(source.stats())
    return writer


def record_bag(
    source: RadarSource,
    out: Path,
    fmt: BagFormat,
    max_frames: int | None = None,
    duration_s: float | None = None,
    on_frame: Callable[[RawFrame], None] | None = None,
) -> tuple[int, int]:
    """Record ``source`` as a ROS bag of RadarFrameFull messages (:mod:`.rosbag`), header
    stamps = start wall time + each frame's start (index x framePeriodicity), and the cfg
    beside it (``<out>.cfg`` for ROS 1, ``radar.cfg`` inside a ROS 2 bag folder), where
    ``replay://`` finds it. Frames with zero-filled gaps are left out (they replay as lost
    frames). Returns (frames written, frames left out)."""
    from onboard_agent.radar.rosbag import BagWriter

    t0 = time.time_ns()
    period_ns = source.radar.frame_period_ms * 1e6
    written = skipped = 0
    with BagWriter(out, source.radar, fmt) as bag:
        for raw in source.raw_frames():
            if duration_s is not None and frame_end_time_s(source.radar, raw.index) > duration_s:
                break
            if raw.zero_filled_bytes or not raw.complete:
                skipped += 1
            else:
                bag.write(raw.data, t0 + round(raw.index * period_ns))
                written += 1
            if on_frame is not None:
                on_frame(raw)
            if max_frames is not None and written + skipped >= max_frames:
                break
    cfg = out.with_suffix(".cfg") if fmt == "ros1" else out / "radar.cfg"
    try:
        cfg.write_text(source.cfg_text)
    except OSError as exc:
        raise UserError(f"{cfg}: cannot write the cfg beside the bag: {exc.strerror}") from None
    return written, skipped
