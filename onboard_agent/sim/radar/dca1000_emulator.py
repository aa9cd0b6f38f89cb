"""A DCA1000EVM stand-in on loopback: the config-port protocol and raw-mode data packets.

It answers the FPGA control protocol of :mod:`onboard_agent.radar.dca1000` on a UDP port
(replying to whoever asked) and, while recording and while its "LVDS input" is active,
streams frames as the FPGA does in raw mode: the byte stream of consecutive frames cut into
packets ``[seq u32][byte_count u48][payload]`` with seq from 1 and byte_count from 0 at
RECORD_START, frame boundaries falling anywhere inside packets. Optional impairments (loss,
duplication, reordering, jitter) are applied on the wire, with counters, so tests know the
exact truth.

The LVDS input is a callable ``frame index -> raw bytes`` (for example the simulator encoding
frames with :func:`onboard_agent.radar.raw.encode_frame`). It is started either at
construction (the radar is assumed to start right after RECORD_START) or by the TI sensor
emulator on ``sensorStart`` (:meth:`Dca1000Emulator.lvds_start`), like the real cable.
Production code never knows it talks to this class.
"""

from __future__ import annotations

import contextlib
import random
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from onboard_agent.background import Background
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.dca1000 import (
    DEFAULT_PACKET_SIZE,
    Cmd,
    FpgaConfig,
    ProtocolError,
    decode_command,
    encode_reply,
    parse_packet_config,
)
from onboard_agent.radar.receiver import HEADER_BYTES, MAX_PAYLOAD, encode_data_packet
from onboard_agent.sim.radar.sensor_emulator import SensorEmulator

FrameBytes = Callable[[int], bytes]
"""Frame index (0-based) -> that frame's raw LVDS bytes."""


@dataclass(frozen=True)
class Impairments:
    """Per-packet wire faults: probabilities in 0..1, jitter in seconds per frame burst."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0


@dataclass
class EmulatorCounters:
    packets_sent: int = 0
    packets_dropped: int = 0
    packets_duplicated: int = 0
    packets_reordered: int = 0
    bytes_streamed: int = 0
    frames_streamed: int = 0
    commands: int = 0


@dataclass
class _Lvds:
    frames: FrameBytes
    frame_period_s: float | None
    num_frames: int | None


class Dca1000Emulator:
    """DCA1000 on 127.0.0.1: ``config_address`` answers commands, data goes to ``data_dest``.

    ``frame_period_s`` None streams as fast as possible (benchmarks); ``num_frames`` None
    streams until stopped. ``mute`` makes the card ignore every command (a dead card).
    """

    def __init__(
        self,
        data_dest: tuple[str, int],
        frames: FrameBytes | None = None,
        frame_period_s: float | None = None,
        num_frames: int | None = None,
        impairments: Impairments | None = None,
        config_bind: tuple[str, int] = ("127.0.0.1", 0),
        version: tuple[int, int] = (2, 8),
        mute: bool = False,
    ) -> None:
        if data_dest[0] not in ("127.0.0.1", "localhost"):
            raise ValueError(f"the emulator only sends to loopback, not {data_dest[0]}")
        self.data_dest = data_dest
        self.impairments = impairments or Impairments()
        self.version = version
        self.mute = mute
        self.counters = EmulatorCounters()
        self.fpga_config: FpgaConfig | None = None
        self.packet_size = DEFAULT_PACKET_SIZE
        self.packet_delay_us = 25.0
        self.recording = False
        self._seq = 1
        self._pos = 0
        self._host: tuple[str, int] | None = None  # where the last command came from
        self._lvds: _Lvds | None = None
        if frames is not None:
            self._lvds = _Lvds(frames, frame_period_s, num_frames)
        self._ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ctrl.bind(config_bind)
        self._ctrl.settimeout(0.05)
        self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._data.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        self._ctrl_thread = Background("dca-emu-ctrl", self._serve, join_timeout_s=None)
        self._stream_thread = Background("dca-emu-data", self._stream, join_timeout_s=None)
        self._stop = self._ctrl_thread.stopping
        self._stream_stop = self._stream_thread.stopping
        self._lock = threading.Lock()
        self.streaming_done = threading.Event()

    # ---- lifecycle -----------------------------------------------------------------------
    @property
    def config_address(self) -> tuple[str, int]:
        addr = self._ctrl.getsockname()
        return str(addr[0]), int(addr[1])

    def start(self) -> Dca1000Emulator:
        self._ctrl_thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._stop_stream()
        self._ctrl_thread.stop()
        self._ctrl.close()
        self._data.close()

    def __enter__(self) -> Dca1000Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the LVDS cable ------------------------------------------------------------------
    def lvds_start(
        self, frames: FrameBytes, frame_period_s: float | None, num_frames: int | None = None
    ) -> None:
        """The radar started streaming (``sensorStart``)."""
        with self._lock:
            self._lvds = _Lvds(frames, frame_period_s, num_frames)
            if self.recording:
                self._start_stream()

    def lvds_stop(self) -> None:
        """The radar stopped streaming (``sensorStop``)."""
        self._stop_stream()
        with self._lock:
            self._lvds = None

    def send_async(self, status: int) -> None:
        """Send an unsolicited status packet (cmd 0x0A) to the host, as the FPGA does on
        errors such as DDR full (bit 7) or LVDS buffer full (bit 9)."""
        if self._host is not None:
            self._ctrl.sendto(encode_reply(Cmd.SYSTEM_ERROR, status), self._host)

    # ---- control port --------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._ctrl.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return
            if self.mute:
                continue
            try:
                cmd, payload = decode_command(data)
            except ProtocolError:
                continue
            self.counters.commands += 1
            self._host = addr
            status = self._handle(cmd, payload)
            self._ctrl.sendto(encode_reply(cmd, status), addr)

    def _handle(self, cmd: int, payload: bytes) -> int:
        if cmd == Cmd.SYSTEM_CONNECT:
            return 0
        if cmd == Cmd.READ_FPGA_VERSION:
            return self.version[0] | self.version[1] << 7
        if cmd == Cmd.RESET_FPGA:
            self._stop_stream()
            self.fpga_config = None
            return 0
        if cmd == Cmd.RESET_AR_DEV:
            return 0
        if cmd == Cmd.CONFIG_FPGA_GEN:
            try:
                self.fpga_config = FpgaConfig.from_payload(payload)
            except ProtocolError:
                return 1
            return 0
        if cmd == Cmd.CONFIG_PACKET_DATA:
            try:
                size, delay = parse_packet_config(payload)
            except ProtocolError:
                return 1
            if not 48 <= size <= 1472:
                return 1
            self.packet_size, self.packet_delay_us = size, delay
            return 0
        if cmd == Cmd.RECORD_START:
            if self.fpga_config is None or self.recording:
                return 1
            with self._lock:
                self.recording = True
                self._seq, self._pos = 1, 0  # both count from RECORD_START
                if self._lvds is not None:
                    self._start_stream()
            return 0
        if cmd == Cmd.RECORD_STOP:
            self._stop_stream()
            self.recording = False
            return 0
        return 1

    # ---- data port -----------------------------------------------------------------------
    def _start_stream(self) -> None:
        if self._stream_thread.running:
            return
        assert self._lvds is not None
        self.streaming_done.clear()
        self._stream_thread.start(self._lvds)

    def _stop_stream(self) -> None:
        self._stream_thread.stop()

    def _payload_size(self) -> int:
        return max(8, min(MAX_PAYLOAD, (self.packet_size - HEADER_BYTES) // 8 * 8))

    def _stream(self, lvds: _Lvds) -> None:
        imp = self.impairments
        rng = random.Random(imp.seed)
        size = self._payload_size()
        seq, pos = self._seq, self._pos  # a radar restart continues the recording's counts
        pending = bytearray()
        held: bytes | None = None
        t0 = time.monotonic()
        k = 0
        c = self.counters

        def send(pkt: bytes) -> None:
            nonlocal held
            if imp.loss and rng.random() < imp.loss:
                c.packets_dropped += 1
                return
            if held is None and imp.reorder and rng.random() < imp.reorder:
                held = pkt  # goes out right after the next packet
                c.packets_reordered += 1
                return
            copies = 2 if imp.duplicate and rng.random() < imp.duplicate else 1
            c.packets_duplicated += copies - 1
            for _ in range(copies):
                self._send(pkt)
            if held is not None:
                self._send(held)
                held = None

        while not self._stream_stop.is_set() and (lvds.num_frames is None or k < lvds.num_frames):
            if lvds.frame_period_s is not None:
                due = t0 + k * lvds.frame_period_s
                if imp.jitter_s:
                    due += rng.uniform(0, imp.jitter_s)
                wait = due - time.monotonic()
                if wait > 0 and self._stream_stop.wait(wait):
                    break
            pending += lvds.frames(k)
            k += 1
            c.frames_streamed += 1
            off = 0
            while len(pending) - off >= size:
                send(encode_data_packet(seq, pos, memoryview(pending)[off : off + size]))
                seq += 1
                pos += size
                off += size
            del pending[:off]
        if pending:  # the FPGA flushes what it holds when the LVDS goes quiet
            send(encode_data_packet(seq, pos, bytes(pending)))
            pos += len(pending)
            seq += 1
        if held is not None:
            self._send(held)
        self._seq, self._pos = seq, pos
        c.bytes_streamed = pos
        self.streaming_done.set()

    def _send(self, pkt: bytes) -> None:
        while True:
            try:
                self._data.sendto(pkt, self.data_dest)
                self.counters.packets_sent += 1
                return
            except BlockingIOError:
                time.sleep(0.0001)
            except OSError:
                return


class EmulatedRadar:
    """A TI sensor-CLI emulator on a pty wired to a DCA1000 emulator: the whole capture rig.

    ``frames_for(radar)`` gives the LVDS frame bytes for the configuration the sensor was
    sent (e.g. ``SimSource(...).frame_bytes``); on ``sensorStart`` the DCA1000 emulator
    streams them to ``data_dest`` every ``frame_period / speed`` seconds (``speed`` None: as
    fast as possible). :meth:`url` is the ``dca1000://`` source string production code opens.
    """

    def __init__(
        self,
        board: str,
        frames_for: Callable[[RadarConfig], FrameBytes],
        speed: float | None = 1.0,
        impairments: Impairments | None = None,
        data_port: int | None = None,
    ) -> None:
        self.data_port = data_port if data_port is not None else free_udp_port()
        self.frames_for = frames_for
        self.speed = speed
        self.dca = Dca1000Emulator(("127.0.0.1", self.data_port), impairments=impairments)
        self.sensor = SensorEmulator(board, on_start=self._on_start, on_stop=self.dca.lvds_stop)

    def _on_start(self, radar: RadarConfig) -> None:
        period = None if self.speed is None else radar.frame_period_ms * 1e-3 / self.speed
        self.dca.lvds_start(self.frames_for(radar), period, radar.num_frames or None)

    def url(self, query: str = "") -> str:
        """``dca1000://`` string for this rig; ``query`` adds options (cfg=, profile=...)."""
        host, port = self.dca.config_address
        base = (
            f"dca1000://{host}:{port}?host=127.0.0.1&config_port=0&data_port={self.data_port}"
            f"&cli={self.sensor.port}"
        )
        return base + ("&" + query if query else "")

    def start(self) -> EmulatedRadar:
        self.dca.start()
        self.sensor.start()
        return self

    def close(self) -> None:
        self.sensor.close()
        self.dca.close()

    def __enter__(self) -> EmulatedRadar:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main(argv: list[str] | None = None) -> None:
    """Run the emulated capture rig for a simulator scene until Ctrl-C.

    ``python -m onboard_agent.sim.radar.dca1000_emulator --board xwr6843isk-ods --scene point``
    prints the ``dca1000://`` source string to open (for example with ``batmobility record``).
    """
    import argparse

    from onboard_agent.sim.radar.source import SimSource, scene_factory

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--board", default="xwr6843isk-ods")
    ap.add_argument("--scene", default="point", help="registered sim scene")
    ap.add_argument("--role", default="down", choices=["down", "front"])
    ap.add_argument("--speed", type=float, default=1.0, help="frame rate x this (0: max)")
    ap.add_argument("--loss", type=float, default=0.0, help="packet loss probability")
    args = ap.parse_args(argv)
    factory = scene_factory(args.scene)

    def frames_for(radar: RadarConfig) -> FrameBytes:
        return SimSource(factory(radar, args.role, {}), radar, args.role).frame_bytes

    speed = args.speed if args.speed > 0 else None
    with EmulatedRadar(args.board, frames_for, speed, Impairments(loss=args.loss)) as rig:
        print(rig.url(f"profile=30hz&role={args.role}"), flush=True)
        print("(change profile=/cfg= as needed; Ctrl-C stops)", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()


if __name__ == "__main__":
    main()
