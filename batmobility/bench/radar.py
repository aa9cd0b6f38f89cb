"""Receiver benchmark: packet reassembly cost and sustained loopback throughput.

Two measurements (``batmobility bench radar``):

1. In-process reassembly of one frame's datagrams (parse + copy + frame emission), median
   and p99 per frame, against a plain reference (parse each header with ``struct``, append
   payloads to a bytearray, slice frames; no loss / duplicate / reorder handling) in the
   same process.
2. Sustained loopback: a sender *process* paces real DCA1000-format packets at a target
   data rate to :class:`~onboard_agent.radar.receiver.Dca1000Receiver` on 127.0.0.1; for each
   rate it reports packets/s, MB/s, packets lost and the receiving process's CPU time per MB.
   Rates are multiples of the fastest profile's data rate over both boards; the elapsed
   time is the sender's, so a sender that cannot reach the target shows a lower rate.
"""

from __future__ import annotations

import multiprocessing as mp
import resource
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard_agent.radar.profile import available_profiles, load_profile
from onboard_agent.radar.receiver import (
    MAX_PAYLOAD,
    Dca1000Receiver,
    StreamReassembler,
    encode_data_packet,
)


def fastest_profile_mbps() -> tuple[str, float]:
    """(profile/role, data rate in Mb/s) of the fastest radar stream among all profiles."""
    best = ("", 0.0)
    for name in available_profiles():
        prof = load_profile(name)
        for role in ("down", "front"):
            rate = prof.radar(role).data_rate_mbps
            if rate > best[1]:
                best = (f"{name}/{role}", rate)
    return best


def frame_datagrams(frame_bytes: int, n_frames: int, seed: int = 0) -> list[bytes]:
    """The datagrams of ``n_frames`` consecutive random frames, 1456-byte payloads."""
    rng = np.random.default_rng(seed)
    stream = rng.integers(0, 256, frame_bytes * n_frames, dtype=np.uint8).tobytes()
    return [
        encode_data_packet(i + 1, off, stream[off : off + MAX_PAYLOAD])
        for i, off in enumerate(range(0, len(stream), MAX_PAYLOAD))
    ]


class ReferenceReassembler:
    """The plain comparison: unpack each header, append payloads, cut frames.

    No loss, duplicate or reorder handling: correct only for a clean in-order stream.
    """

    def __init__(self, frame_bytes: int) -> None:
        self.frame_bytes = frame_bytes
        self._buf = bytearray()

    def push(self, datagram: bytes) -> list[bytes]:
        _seq, _lo, _hi = struct.unpack_from("<IIH", datagram)
        self._buf += datagram[10:]
        out = []
        while len(self._buf) >= self.frame_bytes:
            out.append(bytes(self._buf[: self.frame_bytes]))
            del self._buf[: self.frame_bytes]
        return out


@dataclass(frozen=True)
class Timing:
    median_ms: float
    p99_ms: float


def _per_frame(groups: list[list[bytes]], run: Callable[[list[bytes]], None]) -> Timing:
    t = []
    for group in groups:
        t0 = time.perf_counter()
        run(group)
        t.append(time.perf_counter() - t0)
    arr = np.asarray(t) * 1e3
    return Timing(float(np.median(arr)), float(np.percentile(arr, 99)))


def reassembly_timings(frame_bytes: int, n_frames: int = 300) -> tuple[Timing, Timing]:
    """(ours, reference) time to take one frame's datagrams, per frame."""
    grams = frame_datagrams(frame_bytes, n_frames)
    per = -(-frame_bytes // MAX_PAYLOAD)
    groups = [grams[i : i + per] for i in range(0, len(grams), per)]
    reasm = StreamReassembler(frame_bytes)

    def ours(group: list[bytes]) -> None:
        for d in group:
            reasm.push_datagram(d)

    plain = ReferenceReassembler(frame_bytes)

    def ref(group: list[bytes]) -> None:
        for d in group:
            plain.push(d)

    return _per_frame(groups, ours), _per_frame(groups, ref)


def _sender(port: int, rate_mbps: float, seconds: float, frame_bytes: int, ready: Any,
            elapsed: Any) -> None:
    """Sender process: paced raw-mode packets of a looping 8-frame stream to ``port``."""
    import socket

    grams = frame_datagrams(frame_bytes, 8)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    pps = rate_mbps * 1e6 / 8 / MAX_PAYLOAD
    total = int(pps * seconds)
    ready.wait()
    t0 = time.perf_counter()
    n = len(grams)
    base = 0
    for i in range(total):
        k = i % n
        if k == 0 and i:
            base += n * MAX_PAYLOAD
        g = grams[k]
        pos = base + k * MAX_PAYLOAD
        pkt = (i + 1).to_bytes(4, "little") + pos.to_bytes(6, "little") + g[10:]
        due = t0 + i / pps
        while time.perf_counter() < due:
            pass
        sock.sendto(pkt, ("127.0.0.1", port))
    elapsed.value = time.perf_counter() - t0
    sock.close()


@dataclass(frozen=True)
class Sustained:
    """One loopback run: what was sent, what the receiver took, and its CPU cost."""

    rate_target_mbps: float
    packets_sent: int
    packets: int
    seconds: float
    cpu_s_per_mb: float

    @property
    def lost(self) -> int:
        return self.packets_sent - self.packets

    @property
    def pps(self) -> float:
        return self.packets / self.seconds

    @property
    def mb_s(self) -> float:
        return self.packets * MAX_PAYLOAD / self.seconds / 1e6


def sustained(rate_mbps: float, seconds: float = 2.0, frame_bytes: int = 135168) -> Sustained:
    """Stream ``rate_mbps`` for ``seconds`` from a sender process into the receiver."""
    rx = Dca1000Receiver(frame_bytes, bind=("127.0.0.1", 0), queue_frames=1 << 16)
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    elapsed = ctx.Value("d", 0.0)
    args = (rx.address[1], rate_mbps, seconds, frame_bytes, ready, elapsed)
    proc = ctx.Process(target=_sender, args=args)
    proc.start()
    rx.start()
    time.sleep(1.0)  # let the sender import numpy and build its packets
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    ready.set()
    proc.join()
    time.sleep(0.1)
    rx.stop()
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    sent = int(rate_mbps * 1e6 / 8 / MAX_PAYLOAD * seconds)
    mb = rx.stats.bytes / 1e6
    took = max(float(elapsed.value), 1e-9)
    return Sustained(rate_mbps, sent, rx.stats.packets, took, cpu / mb if mb else float("nan"))
