"""ROS bags of ``RadarFrameFull`` messages (ConnectedSystemsLab/xwr_raw_ros) as a radar source.

Read and written with the pure-Python ``rosbags`` package: ROS 1 ``.bag`` files and ROS 2 bag
folders (sqlite3 or MCAP storage). One message is one frame:

- ``data`` (int16[]): the frame's raw LVDS stream bytes, exactly as the DCA1000 delivers them,
  viewed as little-endian int16 (the driver's frame buffer hands out ``bytes.view(int16)``);
  the sample layout is the cfg's (architecture.md 4.3 ``lvds``);
- ``shape`` (uint32[3]): (chirps per frame = TX slots x loops, RX, samples);
- ``rx`` / ``tx``: channelCfg masks as bit lists, least significant first (15 -> [1,1,1,1]);
- ``chirp_time`` (us, idle + ramp end), ``chirp_slope`` (Hz/s), ``sample_rate`` (sps),
  ``frame_time`` (framePeriodicity, ms), ``range_bias`` and ``rx_phase_bias`` (the
  compRangeBiasAndRxChanPhase numbers), ``platform``, ``adc_output_fmt`` (adcCfg code);
- ``velocity_max`` = 3e8 / f0 / (4 chirp_time) (the driver's per-chirp figure; it gives
  startFreq back), ``velocity_res`` = velocity_max / chirps, ``range_max`` = fs 3e8 / (2 S),
  ``range_res`` = range_max / samples.

The messages lack the idle / ramp split, adcStartTime, the chirp TX order and the IQ swap, so
the data are decoded with a cfg the user gives (``cfg=`` or ``profile=``); every field the
messages do carry is checked against it at TI's resolution. Frame numbers come from the
messages' header stamps (the bag's receive time where a stamp is zero) in frame periods from
the first message; missing, duplicated and reordered messages are counted like UDP loss.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.radar.chirp import ADC_FORMAT_CODES, RadarConfig
from onboard_agent.radar.receiver import RawFrame
from onboard_agent.radar.resolution import resolutions

MSGTYPE = "xwr_raw_ros/msg/RadarFrameFull"
# msg/RadarFrameFull.msg of xwr_raw_ros (the interface, field by field)
MSGDEF = """Header header
string platform
uint8 adc_output_fmt
float32 range_bias
float32[] rx_phase_bias
float32 chirp_time
float32 chirp_slope
float32 frame_time
float32 velocity_max
float32 velocity_res
float32 sample_rate
float32 range_max
float32 range_res
uint8[] rx
uint8[] tx
uint32[] shape
int16[] data
"""
DRIVER_C = 3e8  # the driver's speed of light in velocity_max and range_max, m/s
REORDER_WINDOW = 16  # messages held back to put reordered ones in place
MAX_GAP_FRAMES = 16  # a longer gap is skipped (resync), not zero-filled
BagFormat = Literal["ros1", "sqlite3", "mcap"]
BAG_FORMATS: tuple[str, ...] = ("ros1", "sqlite3", "mcap")


def typestore(ros1: bool) -> Typestore:
    """A typestore with the standard messages of ROS 1 Noetic or ROS 2 Humble plus
    RadarFrameFull."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(MSGDEF, MSGTYPE))
    return store


def _bits(mask: int, width: int) -> list[int]:
    return [mask >> i & 1 for i in range(width)]


def _f32(x: float) -> float:
    return float(np.float32(x))


@dataclass
class BagStats:
    """Message counters of one bag read (frames: emitted, lost ones included)."""

    messages: int = 0
    frames: int = 0
    lost_frames: int = 0  # missing messages, zero-filled and flagged
    duplicates: int = 0
    reordered: int = 0  # arrived after a later frame, put back in place
    late: int = 0  # arrived after its place was emitted; dropped
    invalid: int = 0  # wrong size or shape; dropped
    resyncs: int = 0
    frames_skipped: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def message_problems(msg: Any, radar: RadarConfig) -> list[str]:
    """Every field of a RadarFrameFull message that contradicts ``radar`` (empty = same),
    compared at TI's resolution (float32 message values)."""
    res = resolutions(radar)
    board = radar.board_spec
    p: list[str] = []

    def close(name: str, got: float, want: float, field_name: str, label: str) -> None:
        r = res[field_name]
        if not (r.same(got, want) or math.isclose(got, want, rel_tol=2e-7)):
            p.append(f"{name} = {got:.10g} {r.unit} but the cfg has {label} "
                     f"{want:.10g} {r.unit}")

    if msg.platform != board.platform:
        p.append(f"platform {msg.platform!r} but the cfg's board {board.name} is "
                 f"{board.platform!r}")
    if msg.adc_output_fmt != ADC_FORMAT_CODES[radar.adc_format]:
        p.append(f"adc_output_fmt {msg.adc_output_fmt} but the cfg's adcCfg has "
                 f"{ADC_FORMAT_CODES[radar.adc_format]} ({radar.adc_format})")
    rx, tx, shape = ([int(x) for x in v] for v in (msg.rx, msg.tx, msg.shape))
    if rx != _bits(radar.rx_mask, radar.rx_mask.bit_length()):
        p.append(f"rx {rx} but the cfg's channelCfg rxChannelEn is {radar.rx_mask}")
    if tx != _bits(radar.tx_mask, radar.tx_mask.bit_length()):
        p.append(f"tx {tx} but the cfg's channelCfg txChannelEn is {radar.tx_mask}")
    want_shape = [radar.loops_per_frame * radar.num_tx, radar.num_rx, radar.samples]
    if shape != want_shape:
        p.append(f"shape {shape} but the cfg gives (chirps, rx, samples) {want_shape}")
    close("chirp_time", float(msg.chirp_time), radar.chirp_period_us, "idle_us",
          "profileCfg idleTime + rampEndTime")
    close("chirp_slope / 1e12", float(msg.chirp_slope) / 1e12, radar.slope_mhz_us,
          "slope_mhz_us", "profileCfg freqSlopeConst")
    close("sample_rate / 1e3", float(msg.sample_rate) / 1e3, radar.sample_rate_ksps,
          "sample_rate_ksps", "profileCfg digOutSampleRate")
    close("frame_time", float(msg.frame_time), radar.frame_period_ms, "frame_period_ms",
          "frameCfg framePeriodicity")
    if msg.velocity_max > 0 and msg.chirp_time > 0:
        f0 = DRIVER_C / (4.0 * float(msg.chirp_time) * 1e-6 * float(msg.velocity_max)) / 1e9
        close("startFreq from velocity_max", f0, radar.start_freq_ghz, "start_freq_ghz",
              "profileCfg startFreq")
    if not math.isclose(float(msg.range_bias), radar.range_bias_m, abs_tol=1e-6):
        p.append(f"range_bias {float(msg.range_bias):.6g} m but the cfg's "
                 f"compRangeBiasAndRxChanPhase has {radar.range_bias_m:.6g} m")
    phase = [float(x) for x in msg.rx_phase_bias]
    if len(phase) != len(radar.rx_phase_comp) or not np.allclose(
            phase, radar.rx_phase_comp, rtol=2e-7, atol=1e-7):
        p.append("rx_phase_bias differs from the cfg's compRangeBiasAndRxChanPhase pairs")
    return p


def frame_message(store: Typestore, radar: RadarConfig, data: bytes, stamp_ns: int,
                  seq: int, ros1: bool) -> Any:
    """The RadarFrameFull message the driver publishes for one frame of ``radar``."""
    types = store.types
    time_t = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                   nanosec=stamp_ns % 10**9)
    header_t = types["std_msgs/msg/Header"]
    if ros1:  # the ROS 1 header has a sequence number
        header = header_t(seq=seq, stamp=time_t, frame_id="radar")
    else:
        header = header_t(stamp=time_t, frame_id="radar")
    chirp_time = radar.chirp_period_us
    v_max = DRIVER_C / (radar.start_freq_ghz * 1e9) / (4.0 * chirp_time * 1e-6)
    chirps = radar.loops_per_frame * radar.num_tx
    slope = radar.slope_mhz_us * 1e12
    fs = radar.sample_rate_ksps * 1e3
    range_max = fs * DRIVER_C / (2.0 * slope)
    return types[MSGTYPE](
        header=header, platform=radar.board_spec.platform,
        adc_output_fmt=ADC_FORMAT_CODES[radar.adc_format], range_bias=_f32(radar.range_bias_m),
        rx_phase_bias=np.asarray(radar.rx_phase_comp, dtype=np.float32),
        chirp_time=_f32(chirp_time), chirp_slope=_f32(slope),
        frame_time=_f32(radar.frame_period_ms), velocity_max=_f32(v_max),
        velocity_res=_f32(v_max / chirps), sample_rate=_f32(fs), range_max=_f32(range_max),
        range_res=_f32(range_max / radar.samples),
        rx=np.asarray(_bits(radar.rx_mask, radar.rx_mask.bit_length()), dtype=np.uint8),
        tx=np.asarray(_bits(radar.tx_mask, radar.tx_mask.bit_length()), dtype=np.uint8),
        shape=np.asarray([chirps, radar.num_rx, radar.samples], dtype=np.uint32),
        data=np.frombuffer(data, dtype="<i2").copy(),
    )


class BagWriter:
    """Writes frames of ``radar`` as RadarFrameFull messages on ``topic``: ``ros1`` a ``.bag``
    file, ``sqlite3`` / ``mcap`` a ROS 2 bag folder. Use as a context manager."""

    def __init__(self, path: Path, radar: RadarConfig, fmt: BagFormat = "ros1",
                 topic: str = "/radar_data") -> None:
        if fmt not in BAG_FORMATS:
            raise UserError(f"bag format {fmt!r}: must be one of {', '.join(BAG_FORMATS)}")
        self.path, self.radar = path, radar
        self.ros1 = fmt == "ros1"
        self.store = typestore(self.ros1)
        self.frames = 0
        if path.exists():
            raise UserError(f"{path}: already exists; bags are never overwritten")
        writer: Writer1 | Writer2
        if self.ros1:
            writer = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(path, version=9, storage_plugin=plugin)
        try:
            writer.open()
        except OSError as exc:
            raise UserError(f"{path}: cannot write the bag: {exc.strerror or exc}") from None
        self._writer = writer
        self._conn = writer.add_connection(topic, MSGTYPE, typestore=self.store)

    def write(self, data: bytes, stamp_ns: int, received_ns: int | None = None) -> None:
        """One frame's raw bytes, header stamp ``stamp_ns``; the bag's record time is
        ``received_ns`` (default: the stamp)."""
        msg = frame_message(self.store, self.radar, data, stamp_ns, self.frames, self.ros1)
        raw = (self.store.serialize_ros1(msg, MSGTYPE) if self.ros1
               else self.store.serialize_cdr(msg, MSGTYPE))
        self._writer.write(self._conn, stamp_ns if received_ns is None else received_ns, raw)
        self.frames += 1

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_bag(path: Path, radar: RadarConfig, frames: Sequence[tuple[int, bytes]],
              fmt: BagFormat = "ros1", topic: str = "/radar_data",
              received_ns: Sequence[int] | None = None) -> None:
    """Write ``(header stamp ns, frame bytes)`` pairs with :class:`BagWriter`;
    ``received_ns``: the bag's record time of each message (default: its stamp)."""
    times = [t for t, _ in frames] if received_ns is None else list(received_ns)
    if len(times) != len(frames):
        raise ValueError(f"{len(times)} receive times for {len(frames)} frames")
    with BagWriter(path, radar, fmt, topic) as w:
        for (stamp, data), t in zip(frames, times, strict=True):
            w.write(data, stamp, t)


@dataclass(order=True)
class _Pending:
    index: int
    order: int
    data: bytes = field(compare=False)


class BagFrames:
    """Frames of one topic of a bag, in frame order (see the module docstring)."""

    def __init__(self, path: Path, radar: RadarConfig, topic: str | None = None) -> None:
        self.path = path
        self.radar = radar
        self.stats = BagStats()
        try:
            self._reader = AnyReader([path], default_typestore=typestore(False))
            self._reader.open()
        except Exception as exc:  # rosbags raises its own error types per format
            raise UserError(f"bag {path}: cannot read: {exc}") from None
        found = [c for c in self._reader.connections if c.msgtype.endswith("/RadarFrameFull")]
        topics = sorted({c.topic for c in found})
        if topic is not None:
            found = [c for c in found if c.topic == topic]
        if not found:
            self.close()
            have = ", ".join(topics) or "none"
            want = f" on topic {topic!r}" if topic is not None else ""
            raise UserError(f"bag {path}: no RadarFrameFull messages{want} "
                            f"(RadarFrameFull topics: {have})")
        if len({c.topic for c in found}) > 1:
            self.close()
            raise UserError(f"bag {path}: RadarFrameFull on several topics ({', '.join(topics)})"
                            "; choose one with topic=")
        self.topic = found[0].topic
        self._connections: list[Connection] = found
        self.message_count = sum(c.msgcount for c in found)
        first = next(self._messages(), None)
        if first is None:
            self.close()
            raise UserError(f"bag {path}: topic {self.topic} has no messages")
        problems = message_problems(first[1], radar)
        if problems:
            self.close()
            raise ConfigError([f"topic {self.topic}: {m}" for m in problems], f"bag {path}")

    def _messages(self) -> Iterator[tuple[int, Any]]:
        """(time ns: header stamp, else receive time; message) in bag order."""
        for conn, t_bag, raw in self._reader.messages(connections=self._connections):
            msg: Any = self._reader.deserialize(raw, conn.msgtype)
            stamp = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
            yield (stamp or int(t_bag)), msg

    def __iter__(self) -> Iterator[RawFrame]:
        r, st = self.radar, self.stats
        size = r.bytes_per_frame
        period_ns = r.frame_period_ms * 1e6
        shape = [r.loops_per_frame * r.num_tx, r.num_rx, r.samples]
        pending: list[_Pending] = []
        emitted: set[int] = set()
        t0: int | None = None
        newest = -1
        nxt = 0
        for order, (t, msg) in enumerate(self._messages()):
            st.messages += 1
            data = np.asarray(msg.data)
            if data.size * 2 != size or [int(x) for x in msg.shape] != shape:
                st.invalid += 1
                continue
            t0 = t if t0 is None else t0
            index = round((t - t0) / period_ns)
            if index < newest:
                st.reordered += 1
            newest = max(newest, index)
            heapq.heappush(pending, _Pending(index, order, data.astype("<i2").tobytes()))
            while len(pending) > REORDER_WINDOW:
                nxt = yield from self._emit(heapq.heappop(pending), nxt, emitted)
        while pending:
            nxt = yield from self._emit(heapq.heappop(pending), nxt, emitted)

    def _emit(self, item: _Pending, nxt: int,
              emitted: set[int]) -> Generator[RawFrame, None, int]:
        st = self.stats
        size = self.radar.bytes_per_frame
        if item.index < nxt:
            if item.index in emitted:
                st.duplicates += 1
            else:
                st.late += 1
            return nxt
        gap = item.index - nxt
        if gap > MAX_GAP_FRAMES:
            st.resyncs += 1
            st.frames_skipped += gap
        else:
            for k in range(nxt, item.index):
                st.lost_frames += 1
                st.frames += 1
                yield RawFrame(k, bytes(size), size)
        emitted.add(item.index)
        st.frames += 1
        yield RawFrame(item.index, item.data, 0)
        return item.index + 1

    def close(self) -> None:
        self._reader.close()
