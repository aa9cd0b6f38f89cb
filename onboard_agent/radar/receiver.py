"""DCA1000 raw-mode data port: packet parsing, stream reassembly into frames, UDP receiver.

A data packet is ``[seq u32][byte_count u48][payload]`` (docs/radar-io.md, The receiver);
``byte_count`` is the stream position of the payload's first byte, counted from
RECORD_START. Frame ``k`` occupies stream bytes ``[k F, (k+1) F)`` (F = bytes per frame), so
frame boundaries come from byte counts alone and never drift after a loss.

:class:`StreamReassembler` is the pure logic (no sockets): packets that arrive in order are
copied straight into the current frame; packets from the future wait in a small heap (the
reorder window, in packets); when the window overflows or the stream goes idle, the gap
before the oldest waiting packet is zero-filled and the frames it touches are flagged.
A packet that brings no new bytes is dropped and counted: ``late`` when its bytes had been
given up and zero-filled, a duplicate otherwise (or when the same byte count already waits in
the heap). Lost packets are counted from seq gaps, lost bytes from byte counts. A jump
beyond ``max_gap_bytes`` (a corrupt byte count, or a very long outage) resynchronises at the
frame boundary of the new position instead of emitting thousands of empty frames.

:class:`Dca1000Receiver` runs the reassembler on a UDP socket with a large receive buffer in
a background thread and hands assembled frames to a bounded queue.
"""

from __future__ import annotations

import heapq
import queue
import socket
import struct
import time
from collections import deque
from dataclasses import asdict, dataclass

from onboard_agent.background import Background
from onboard_agent.errors import UserError

HEADER_BYTES = 10
MAX_PAYLOAD = 1456  # raw-mode payload the FPGA sends; larger payloads are impossible
MAX_BYTE_COUNT = (1 << 48) - 1
_HEADER = struct.Struct("<IIH")  # seq, byte_count low 32 bits, byte_count high 16 bits


class PacketError(ValueError):
    """A datagram that cannot be a DCA1000 data packet."""


def parse_data_packet(data: bytes | bytearray | memoryview) -> tuple[int, int, memoryview]:
    """-> (seq, byte_count, payload view). Raises PacketError for impossible packets."""
    n = len(data) - HEADER_BYTES
    if n <= 0 or n > MAX_PAYLOAD or n & 1:
        if n <= 0:
            raise PacketError(f"data packet of {n + HEADER_BYTES} bytes has no payload "
                              "(header is 10 bytes)")
        if n > MAX_PAYLOAD:
            raise PacketError(f"payload of {n} bytes exceeds the {MAX_PAYLOAD}-byte maximum")
        raise PacketError(f"payload of {n} bytes is not whole int16 samples")
    seq, lo, hi = _HEADER.unpack_from(data)
    byte_count = lo | hi << 32
    if byte_count & 1:
        raise PacketError(f"byte_count {byte_count} is odd (the stream is int16 samples)")
    return seq, byte_count, memoryview(data)[HEADER_BYTES:]


def encode_data_packet(seq: int, byte_count: int, payload: bytes | memoryview) -> bytes:
    """A data packet as the FPGA sends it."""
    return (
        (seq & 0xFFFFFFFF).to_bytes(4, "little")
        + byte_count.to_bytes(6, "little")
        + bytes(payload)
    )


@dataclass(frozen=True)
class RawFrame:
    """One frame's raw stream bytes, as reassembled from packets."""

    index: int
    data: bytes
    zero_filled_bytes: int
    complete: bool = True
    # time.perf_counter() s when the receiver completed the frame (its last byte taken off
    # the socket; for a frame cut short, when it gave up on it); live receivers only. The
    # start of the agent's end-to-end latency.
    t_complete: float | None = None


@dataclass
class ReceiverStats:
    """Counters of one stream (packets and bytes are the valid ones taken)."""

    packets: int = 0
    bytes: int = 0
    lost_packets: int = 0
    lost_bytes: int = 0
    duplicates: int = 0
    reordered: int = 0
    late: int = 0
    invalid: int = 0
    resyncs: int = 0
    frames_complete: int = 0
    frames_flagged: int = 0
    frames_skipped: int = 0
    frames_dropped: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class StreamReassembler:
    """Byte-count based reassembly of one data port's stream into frames of ``frame_bytes``."""

    def __init__(
        self,
        frame_bytes: int,
        window_packets: int = 64,
        max_gap_bytes: int | None = None,
        stats: ReceiverStats | None = None,
    ) -> None:
        if frame_bytes <= 0 or frame_bytes % 2:
            raise UserError(f"frame_bytes {frame_bytes} must be a positive even number")
        self.frame_bytes = frame_bytes
        self.window_packets = max(0, window_packets)
        self.max_gap_bytes = max_gap_bytes if max_gap_bytes is not None else 16 * frame_bytes
        self.stats = stats if stats is not None else ReceiverStats()
        self._pos = 0  # stream bytes committed so far
        self._frame = bytearray(frame_bytes)
        self._frame_index = 0
        self._frame_start = 0  # stream position of the open frame's first byte
        self._frame_zero = 0
        self._last_seq: int | None = None
        self._max_seq = -1
        self._pending: list[tuple[int, int, bytes]] = []  # (byte_count, seq, payload)
        self._pending_at: set[int] = set()  # byte counts waiting in the heap
        self._holes: deque[tuple[int, int]] = deque(maxlen=256)  # recent [start, end) not received
        self._out: list[RawFrame] = []

    @property
    def position(self) -> int:
        """Stream bytes committed (received or zero-filled) so far."""
        return self._pos

    def push_datagram(self, data: bytes | bytearray | memoryview) -> list[RawFrame]:
        """Parse one datagram and take it; invalid ones are counted and skipped."""
        try:
            seq, byte_count, payload = parse_data_packet(data)
        except PacketError:
            self.stats.invalid += 1
            return []
        return self.push(seq, byte_count, payload)

    def push(self, seq: int, byte_count: int, payload: bytes | memoryview) -> list[RawFrame]:
        """Take one packet; returns the frames it completed (oldest first)."""
        st = self.stats
        n = len(payload)
        if byte_count + n <= self._pos:  # nothing new: a late arrival or a duplicate
            if self._in_hole(byte_count, byte_count + n):
                st.late += 1
            else:
                st.duplicates += 1
            return []
        if byte_count in self._pending_at:
            st.duplicates += 1
            return []
        st.packets += 1
        st.bytes += n
        if seq < self._max_seq:
            st.reordered += 1
        else:
            self._max_seq = seq
        if byte_count == self._pos and not self._pending:
            self._commit(seq, byte_count, payload)
        else:
            heapq.heappush(self._pending, (byte_count, seq, bytes(payload)))
            self._pending_at.add(byte_count)
            self._drain(force=False)
        if not self._out:
            return []
        out, self._out = self._out, []
        return out

    def expire(self) -> list[RawFrame]:
        """The stream went idle: zero-fill up to every waiting packet and commit them."""
        self._drain(force=True)
        out, self._out = self._out, []
        return out

    def finish(self) -> list[RawFrame]:
        """End of stream: commit what waits; a partly filled last frame is zero-padded and
        returned with ``complete=False``."""
        self._drain(force=True)
        used = self._pos - self._frame_start
        if used > 0:
            missing = self.frame_bytes - used
            self._frame[used:] = bytes(missing)
            self._frame_zero += missing
            self._emit(complete=False)
            self._pos = self._frame_start
        out, self._out = self._out, []
        return out

    # ---- internals -----------------------------------------------------------------------
    def _in_hole(self, start: int, end: int) -> bool:
        return any(a < end and start < b for a, b in self._holes)

    def _drain(self, force: bool) -> None:
        pend = self._pending
        while pend:
            byte_count, seq, payload = pend[0]
            if byte_count + len(payload) <= self._pos:  # covered meanwhile: an overlap
                heapq.heappop(pend)
                self._pending_at.discard(byte_count)
                self.stats.late += 1
                continue
            if byte_count > self._pos and not force and len(pend) <= self.window_packets:
                return
            heapq.heappop(pend)
            self._pending_at.discard(byte_count)
            self._commit(seq, byte_count, payload)

    def _commit(self, seq: int, byte_count: int, payload: bytes | memoryview) -> None:
        last = self._last_seq
        if last is None:
            if byte_count > 0 and seq > 1:
                self.stats.lost_packets += seq - 1
            self._last_seq = seq
        elif seq > last:
            if seq > last + 1:
                self.stats.lost_packets += seq - last - 1
            self._last_seq = seq
        gap = byte_count - self._pos
        if gap > self.max_gap_bytes:
            self._resync(byte_count)
        elif gap > 0:
            self._zero_fill(gap)
        elif gap < 0:  # overlaps committed bytes: keep only the new tail
            payload = memoryview(payload)[-gap:]
        self._write(payload)

    def _resync(self, byte_count: int) -> None:
        st = self.stats
        st.resyncs += 1
        used = self._pos - self._frame_start
        if used > 0:  # close the open frame: zero-fill its tail
            self._zero_fill(self.frame_bytes - used)
        new_index = byte_count // self.frame_bytes
        st.frames_skipped += new_index - self._frame_index
        self._holes.append((self._pos, new_index * self.frame_bytes))
        self._frame_index = new_index
        self._frame_start = self._pos = new_index * self.frame_bytes
        self._frame_zero = 0
        head = byte_count - self._pos
        if head:
            self._zero_fill(head)

    def _zero_fill(self, n: int) -> None:
        self.stats.lost_bytes += n
        self._holes.append((self._pos, self._pos + n))
        while n > 0:
            off = self._pos - self._frame_start
            k = min(n, self.frame_bytes - off)
            self._frame[off : off + k] = bytes(k)
            self._frame_zero += k
            self._pos += k
            n -= k
            if off + k == self.frame_bytes:
                self._emit(complete=True)

    def _write(self, payload: bytes | memoryview) -> None:
        n = len(payload)
        off = self._pos - self._frame_start
        if off + n < self.frame_bytes:  # the common case: inside the open frame
            self._frame[off : off + n] = payload
            self._pos += n
            return
        mv = memoryview(payload)
        while len(mv):
            off = self._pos - self._frame_start
            k = min(len(mv), self.frame_bytes - off)
            self._frame[off : off + k] = mv[:k]
            self._pos += k
            mv = mv[k:]
            if off + k == self.frame_bytes:
                self._emit(complete=True)

    def _emit(self, complete: bool) -> None:
        frame = RawFrame(self._frame_index, bytes(self._frame), self._frame_zero, complete,
                         time.perf_counter())
        if frame.zero_filled_bytes or not complete:
            self.stats.frames_flagged += 1
        else:
            self.stats.frames_complete += 1
        self._out.append(frame)
        self._frame_index += 1
        self._frame_start += self.frame_bytes
        self._frame_zero = 0


class Dca1000Receiver:
    """UDP receiver of one DCA1000 data port, reassembling frames in a background thread.

    ``bind``: local (ip, port) (real hardware sends to the host's port 4098). Frames go to a
    bounded queue of ``queue_frames``; when the consumer falls behind, the oldest frame is
    dropped and counted (``frames_dropped``), the receive loop never blocks.
    """

    def __init__(
        self,
        frame_bytes: int,
        bind: tuple[str, int] = ("127.0.0.1", 4098),
        rcvbuf_bytes: int = 16 << 20,
        window_packets: int = 64,
        idle_s: float = 0.05,
        queue_frames: int = 64,
    ) -> None:
        self.stats = ReceiverStats()
        self.reassembler = StreamReassembler(frame_bytes, window_packets, stats=self.stats)
        self.frames: queue.Queue[RawFrame | None] = queue.Queue(maxsize=queue_frames)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        try:
            self._sock.bind(bind)
        except OSError as exc:
            self._sock.close()
            raise UserError(
                f"cannot bind the DCA1000 data port {bind[0]}:{bind[1]}: {exc}"
            ) from None
        self._sock.settimeout(idle_s)
        self.rcvbuf_bytes = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._rx = Background("dca1000-rx", self._run, join_timeout_s=None)
        self._stop = self._rx.stopping

    @property
    def native_thread_id(self) -> int | None:
        """The OS id of the receive thread (None before :meth:`start`)."""
        return self._rx.native_id

    @property
    def address(self) -> tuple[str, int]:
        addr = self._sock.getsockname()
        return str(addr[0]), int(addr[1])

    def start(self) -> Dca1000Receiver:
        self._rx.start()
        return self

    def stop(self) -> None:
        """Stop receiving; the last partial frame is emitted (flagged), then ``None``."""
        self._rx.stop()
        self._sock.close()

    def _put(self, frames: list[RawFrame]) -> None:
        for f in frames:
            while True:
                try:
                    self.frames.put_nowait(f)
                    break
                except queue.Full:
                    try:
                        self.frames.get_nowait()
                        self.stats.frames_dropped += 1
                    except queue.Empty:
                        pass

    def _run(self) -> None:
        buf = bytearray(2048)
        mv = memoryview(buf)
        sock = self._sock
        reasm = self.reassembler
        while not self._stop.is_set():
            try:
                n = sock.recv_into(buf)
            except TimeoutError:
                self._put(reasm.expire())
                continue
            except OSError:
                break
            frames = reasm.push_datagram(mv[:n])
            if frames:
                self._put(frames)
        sock.setblocking(False)  # take what is still queued in the socket, then finish
        while True:
            try:
                n = sock.recv_into(buf)
            except OSError:
                break
            self._put(reasm.push_datagram(mv[:n]))
        self._put(reasm.finish())
        self._put_end()

    def _put_end(self) -> None:
        try:
            self.frames.put_nowait(None)
        except queue.Full:
            self.frames.get_nowait()
            self.stats.frames_dropped += 1
            self.frames.put_nowait(None)
