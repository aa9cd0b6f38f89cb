"""One radar source interface for hardware and recordings (the simulator adds ``sim://``).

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
Other schemes are opened by the ``openers`` passed to :func:`open_source`: the simulator's
``sim://`` is opened by :func:`onboard_agent.sim.radar.source.open_source`, which passes its own
opener here (radar/ knows nothing of the simulator).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from urllib.parse import SplitResult, parse_qsl, urlencode, urlsplit, urlunsplit

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.inputs import read_text
from onboard_agent.radar.capture import CaptureReader
from onboard_agent.radar.cfg import (
    cfg_text,
    parse_cfg,
    radar_config_from_cfg,
    raw_streaming_problems,
)
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import CubeAssembler, RadarFrame, frame_end_time_s
from onboard_agent.radar.dca1000 import (
    CONFIG_PORT,
    DATA_PORT,
    FPGA_IP,
    HOST_IP,
    Dca1000Control,
    FpgaConfig,
)
from onboard_agent.radar.profile import Profile, load_profile
from onboard_agent.radar.receiver import Dca1000Receiver, RawFrame
from onboard_agent.radar.sensor import SensorCli


class RadarSilent(UserError):
    """No radar data for a live source's ``timeout_s``: the sensor stopped, or the LVDS cable,
    the DCA1000 or the Ethernet link went quiet. The source stays open: data that comes back
    is received again (:func:`frames_through_silence`)."""

    def __init__(self, message: str, seconds: float) -> None:
        super().__init__(message)
        self.seconds = seconds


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


def frames_through_silence(
    src: RadarSource, stop: threading.Event, on_silent: Callable[[RadarSilent], None],
    on_resumed: Callable[[float], None],
) -> Iterator[RawFrame]:
    """``src``'s raw frames, waiting out its silences (:class:`RadarSilent`) instead of ending:
    ``on_silent`` hears of each silence once, when it is noticed; ``on_resumed`` gets its
    length (s) when data arrives again. Ends when the source ends or ``stop`` is set."""
    silent_since: float | None = None
    while not stop.is_set():
        try:
            for raw in src.raw_frames():
                if silent_since is not None:
                    on_resumed(time.monotonic() - silent_since)
                    silent_since = None
                yield raw
            return
        except RadarSilent as exc:
            if silent_since is None:
                silent_since = time.monotonic() - exc.seconds
                on_silent(exc)


def pace(t0: float, radar: RadarConfig, index: int) -> None:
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
                pace(t0, self.radar, raw.index)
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
                pace(t0, self.radar, raw.index)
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
    radar, text, role, profile = radar_from_options(opts, url)
    if from_cfg and not role_given:
        role = "down" if radar.num_virtual == 12 else "front"
    return BagSource(path, radar, text, role, profile, topic, realtime, url)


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
        self._delivered = 0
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
        """The received frames; after a :class:`RadarSilent` a new call goes on where the last
        one stopped (``frames`` counts over all calls)."""
        while self.num_frames is None or self._delivered < self.num_frames:
            try:
                frame = self.receiver.frames.get(timeout=self.timeout_s)
            except queue.Empty:
                raise RadarSilent(
                    f"no radar data for {self.timeout_s:g} s on UDP port "
                    f"{self.receiver.address[1]} ({self.receiver.stats.packets} packets so "
                    "far): is the sensor started and lvdsStreamCfg enabled?", self.timeout_s
                ) from None
            if frame is None:
                return
            self.control.poll_async()
            self._delivered += 1
            yield frame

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


# ---- URL parsing -----------------------------------------------------------------------------
SCHEMES = ("dca1000", "replay")
"""The schemes this module opens itself."""

UrlOpener = Callable[[str, Profile | None], RadarSource]
"""(source URL, Profile the source follows or None) -> an opened source."""


RadarChoice = tuple[RadarConfig, str, str, str | None]


def radar_from_options(opts: dict[str, str], what: str,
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


def int_option(opts: dict[str, str], key: str, what: str, default: int | None) -> int | None:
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
    """Set ``profile`` (its name) and ``role`` on the URL of a live source (any scheme but
    ``replay://``, which follows its recording); the Profile object itself goes to
    :func:`open_source`."""
    parts = urlsplit(url)
    if parts.scheme in ("replay", ""):
        return url
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    query.pop("cfg", None)
    query.update(profile=profile.name, role=role)
    return urlunsplit(parts._replace(query=urlencode(query)))


def url_options(url: str) -> tuple[SplitResult, dict[str, str], bool]:
    """-> (split URL, query options, ``realtime``) with ``realtime`` taken out."""
    parts = urlsplit(url)
    opts = dict(parse_qsl(parts.query, keep_blank_values=True))
    realtime = opts.pop("realtime", "0") not in ("0", "", "false", "no")
    return parts, opts, realtime


def open_source(url: str, profile: Profile | None = None,
                openers: Mapping[str, UrlOpener] | None = None) -> RadarSource:
    """Open ``dca1000://`` or ``replay://`` (module docstring), or a scheme of ``openers``
    (scheme -> :data:`UrlOpener`). ``profile``: the Profile object a live source follows
    (the agent's current one, custom profiles included); without it the URL's ``profile=``
    name is loaded."""
    given = profile
    more = dict(openers or {})
    parts, opts, realtime = url_options(url)
    scheme = parts.scheme
    if scheme in more:
        return more[scheme](url, profile)
    if scheme not in SCHEMES:
        raise ConfigError(
            f"source {url!r}: scheme {scheme or '(none)'!r} is not one of "
            f"{', '.join(s + '://' for s in (*SCHEMES, *more))}"
        )
    if scheme == "replay":
        path = Path(parts.netloc + parts.path)
        return (_bag_source(path, opts, realtime, url) if is_bag(path)
                else ReplaySource(path, realtime=realtime, url=url))
    fpga = _host_port(parts.netloc, FPGA_IP, CONFIG_PORT, url)
    frames = int_option(opts, "frames", url, None)
    host = opts.pop("host", HOST_IP)
    config_port = int_option(opts, "config_port", url, CONFIG_PORT)
    data_port = int_option(opts, "data_port", url, DATA_PORT)
    cli = opts.pop("cli", None)
    try:
        delay = float(opts.pop("delay_us", "25"))
        timeout = float(opts.pop("timeout_s", "2"))
    except ValueError:
        raise ConfigError(f"source {url!r}: delay_us / timeout_s must be numbers") from None
    radar, text, role, prof_name = radar_from_options(opts, url, given)
    assert config_port is not None and data_port is not None
    return Dca1000Source(
        radar, text, role, fpga, host, config_port, data_port, cli, delay, frames, timeout,
        prof_name, url,
    )
