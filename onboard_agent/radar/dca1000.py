"""DCA1000EVM FPGA control protocol on the config port (docs/radar-io.md).

Request: ``5A A5 | cmd u16 | size u16 | payload | AA EE``; reply: 8 bytes
``5A A5 | cmd u16 | status u16 | AA EE`` (status 0 = success; READ_FPGA_VERSION puts the
version in the status field). The FPGA also sends unsolicited async-status packets (cmd
0x0A); :class:`Dca1000Control` records them and keeps waiting for the reply it asked for.

The factory addresses (FPGA 192.168.33.180, host 192.168.33.30, ports 4096 / 4098) are only
defaults for real hardware; tests and the demo talk to the emulator on 127.0.0.1.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from enum import IntEnum

from onboard_agent.errors import UserError

HEADER = 0xA55A
FOOTER = 0xEEAA
FPGA_IP = "192.168.33.180"
HOST_IP = "192.168.33.30"
CONFIG_PORT = 4096
DATA_PORT = 4098
REPLY_SIZE = 8
MAX_PACKET_SIZE = 1472
MIN_PACKET_SIZE = 48
DEFAULT_PACKET_SIZE = 1470  # what TI's DLL sends; the FPGA then carries 1456-byte payloads
TICK_NS = 8  # CONFIG_PACKET_DATA delay unit on the wire


class Cmd(IntEnum):
    RESET_FPGA = 0x01
    RESET_AR_DEV = 0x02
    CONFIG_FPGA_GEN = 0x03
    CONFIG_EEPROM = 0x04
    RECORD_START = 0x05
    RECORD_STOP = 0x06
    SYSTEM_CONNECT = 0x09
    SYSTEM_ERROR = 0x0A
    CONFIG_PACKET_DATA = 0x0B
    READ_FPGA_VERSION = 0x0E


ADC_BITS_FORMAT = {12: 1, 14: 2, 16: 3}  # CONFIG_FPGA_GEN data format byte


class Dca1000Error(UserError):
    """The DCA1000 did not answer, answered wrongly, or reported failure."""


class ProtocolError(ValueError):
    """Bytes that are not a well-formed control packet."""


def encode_command(cmd: int, payload: bytes = b"") -> bytes:
    """A config-port request packet."""
    return struct.pack("<HHH", HEADER, cmd, len(payload)) + payload + struct.pack("<H", FOOTER)


def decode_command(data: bytes) -> tuple[int, bytes]:
    """Parse a request packet -> (cmd, payload); ProtocolError if malformed."""
    if len(data) < 8:
        raise ProtocolError(f"request of {len(data)} bytes is shorter than 8")
    head, cmd, size = struct.unpack_from("<HHH", data)
    if head != HEADER:
        raise ProtocolError(f"bad header 0x{head:04X}, expected 0x{HEADER:04X}")
    if len(data) != 8 + size:
        raise ProtocolError(f"size field {size} does not match the {len(data)}-byte packet")
    (foot,) = struct.unpack_from("<H", data, 6 + size)
    if foot != FOOTER:
        raise ProtocolError(f"bad footer 0x{foot:04X}, expected 0x{FOOTER:04X}")
    return cmd, bytes(data[6 : 6 + size])


def encode_reply(cmd: int, status: int) -> bytes:
    return struct.pack("<HHHH", HEADER, cmd, status, FOOTER)


def decode_reply(data: bytes) -> tuple[int, int]:
    """Parse an 8-byte reply -> (cmd, status); ProtocolError if malformed."""
    if len(data) != REPLY_SIZE:
        raise ProtocolError(f"reply of {len(data)} bytes, expected {REPLY_SIZE}")
    head, cmd, status, foot = struct.unpack("<HHHH", data)
    if head != HEADER or foot != FOOTER:
        raise ProtocolError(f"bad reply framing 0x{head:04X} .. 0x{foot:04X}")
    return cmd, status


@dataclass(frozen=True)
class FpgaConfig:
    """CONFIG_FPGA_GEN payload: raw logging, 2-lane LVDS, LVDS capture, Ethernet stream."""

    adc_bits: int = 16
    logging_mode: int = 1  # 1 raw, 2 multi (data-separated)
    lvds_mode: int = 2  # 1 = 4-lane, 2 = 2-lane (xWR16/18/68)
    transfer_mode: int = 1  # 1 LVDS capture, 2 playback
    capture_mode: int = 2  # 2 Ethernet stream
    timer_s: int = 30

    def payload(self) -> bytes:
        if self.adc_bits not in ADC_BITS_FORMAT:
            raise Dca1000Error(f"adc_bits {self.adc_bits}: the DCA1000 supports 12, 14 or 16")
        if not 0 <= self.timer_s <= 255:
            raise Dca1000Error(f"timer_s {self.timer_s} outside 0..255")
        return bytes(
            [
                self.logging_mode,
                self.lvds_mode,
                self.transfer_mode,
                self.capture_mode,
                ADC_BITS_FORMAT[self.adc_bits],
                self.timer_s,
            ]
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> FpgaConfig:
        if len(payload) != 6:
            raise ProtocolError(f"CONFIG_FPGA_GEN payload of {len(payload)} bytes, expected 6")
        bits = {v: k for k, v in ADC_BITS_FORMAT.items()}.get(payload[4])
        if bits is None:
            raise ProtocolError(f"CONFIG_FPGA_GEN data format {payload[4]} not in 1..3")
        return cls(bits, payload[0], payload[1], payload[2], payload[3], payload[5])


def packet_config_payload(packet_size: int = DEFAULT_PACKET_SIZE, delay_us: float = 25.0) -> bytes:
    """CONFIG_PACKET_DATA payload: packet size (bytes), delay in 8 ns ticks, reserved 0."""
    if not MIN_PACKET_SIZE <= packet_size <= MAX_PACKET_SIZE:
        raise Dca1000Error(
            f"packet_size {packet_size} outside {MIN_PACKET_SIZE}..{MAX_PACKET_SIZE} bytes"
        )
    if not 5.0 <= delay_us <= 500.0:
        raise Dca1000Error(f"packet delay {delay_us:g} us outside 5..500 us")
    ticks = round(delay_us * 1000 / TICK_NS)
    return struct.pack("<HHH", packet_size, ticks, 0)


def parse_packet_config(payload: bytes) -> tuple[int, float]:
    """-> (packet size bytes, delay us)."""
    if len(payload) != 6:
        raise ProtocolError(f"CONFIG_PACKET_DATA payload of {len(payload)} bytes, expected 6")
    size, ticks, _ = struct.unpack("<HHH", payload)
    return size, ticks * TICK_NS / 1000.0


def fpga_version(status: int) -> tuple[int, int, bool]:
    """READ_FPGA_VERSION status -> (major, minor, playback bitfile)."""
    return status & 0x7F, (status >> 7) & 0x7F, bool(status >> 14 & 1)


@dataclass
class Dca1000Control:
    """Client of the DCA1000 config port.

    ``fpga`` is the card's (ip, config port); ``bind`` the local (ip, port) replies come to
    (real hardware replies to the host's port 4096). Every command waits ``timeout_s`` for
    its reply and retries ``retries`` times before raising :class:`Dca1000Error`.
    """

    fpga: tuple[str, int] = (FPGA_IP, CONFIG_PORT)
    bind: tuple[str, int] = (HOST_IP, CONFIG_PORT)
    timeout_s: float = 1.0
    retries: int = 2
    async_status: list[int] = field(default_factory=list)
    _sock: socket.socket | None = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def open(self) -> Dca1000Control:
        if self._sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(self.bind)
            except OSError as exc:
                sock.close()
                raise Dca1000Error(
                    f"cannot bind the DCA1000 config port {self.bind[0]}:{self.bind[1]}: {exc} "
                    "(the host NIC must own this address)"
                ) from None
            self._sock = sock
        return self

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Dca1000Control:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def local_address(self) -> tuple[str, int]:
        assert self._sock is not None, "open() first"
        addr = self._sock.getsockname()
        return str(addr[0]), int(addr[1])

    def poll_async(self) -> list[int]:
        """Take the unsolicited status packets (SYSTEM_ERROR, cmd 0x0A) waiting on the socket.

        Returns the new status values (also appended to ``async_status``); the meaning of the
        bits is listed in docs/radar-io.md, The receiver (DDR full, LVDS buffer full...).
        """
        sock = self._sock
        new: list[int] = []
        # The radar thread polls while another thread may be in command(): the lock keeps
        # one user on the socket (a poll that would wait is skipped, it is only a poll).
        if sock is None or not self._lock.acquire(blocking=False):
            return new
        try:
            sock.setblocking(False)  # command() sets its own timeout before every receive
            while True:
                try:
                    data = sock.recv(2048)
                except (BlockingIOError, InterruptedError):
                    break
                try:
                    rcmd, status = decode_reply(data)
                except ProtocolError:
                    continue
                if rcmd == Cmd.SYSTEM_ERROR:
                    new.append(status)
        finally:
            self._lock.release()
        self.async_status.extend(new)
        return new

    def command(self, cmd: Cmd, payload: bytes = b"") -> int:
        """Send one command and return the status of its reply (raises on timeout)."""
        with self._lock:
            return self._command(cmd, payload)

    def _command(self, cmd: Cmd, payload: bytes) -> int:
        sock = self.open()._sock
        assert sock is not None
        packet = encode_command(cmd, payload)
        for _ in range(self.retries + 1):
            sock.settimeout(self.timeout_s)
            sock.sendto(packet, self.fpga)
            deadline = time.monotonic() + self.timeout_s
            while (left := deadline - time.monotonic()) > 0:
                sock.settimeout(left)
                try:
                    data, _addr = sock.recvfrom(2048)
                except TimeoutError:
                    break
                try:
                    rcmd, status = decode_reply(data)
                except ProtocolError:
                    continue
                if rcmd == Cmd.SYSTEM_ERROR and cmd != Cmd.SYSTEM_ERROR:
                    self.async_status.append(status)
                    continue
                if rcmd == cmd:
                    return status
        raise Dca1000Error(
            f"DCA1000 at {self.fpga[0]}:{self.fpga[1]} did not answer {cmd.name} "
            f"({self.retries + 1} tries, {self.timeout_s:g} s each); check power, the "
            "Ethernet link, SW2.5 (software config) and the host address"
        )

    def _ok(self, cmd: Cmd, payload: bytes = b"") -> None:
        status = self.command(cmd, payload)
        if status != 0:
            raise Dca1000Error(f"DCA1000 refused {cmd.name} (status {status})")

    def connect(self) -> None:
        self._ok(Cmd.SYSTEM_CONNECT)

    def reset_fpga(self) -> None:
        self._ok(Cmd.RESET_FPGA)

    def reset_radar(self) -> None:
        self._ok(Cmd.RESET_AR_DEV)

    def configure_fpga(self, config: FpgaConfig) -> None:
        self._ok(Cmd.CONFIG_FPGA_GEN, config.payload())

    def configure_packets(
        self, packet_size: int = DEFAULT_PACKET_SIZE, delay_us: float = 25.0
    ) -> None:
        self._ok(Cmd.CONFIG_PACKET_DATA, packet_config_payload(packet_size, delay_us))

    def read_version(self) -> tuple[int, int, bool]:
        return fpga_version(self.command(Cmd.READ_FPGA_VERSION))

    def record_start(self) -> None:
        self._ok(Cmd.RECORD_START)

    def record_stop(self) -> None:
        self._ok(Cmd.RECORD_STOP)

    def bring_up(self, config: FpgaConfig, packet_delay_us: float = 25.0) -> tuple[int, int, bool]:
        """connect, read version, configure FPGA and packets (reference 1.5); -> version."""
        self.connect()
        version = self.read_version()
        self.configure_fpga(config)
        self.connect()  # the FPGA may be busy right after CONFIG_FPGA_GEN; this polls it
        self.configure_packets(DEFAULT_PACKET_SIZE, packet_delay_us)
        return version
