"""Data-packet parser and stream reassembly: exact accounting under loss, dup, reorder."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.radar.receiver import (
    MAX_PAYLOAD,
    PacketError,
    RawFrame,
    StreamReassembler,
    encode_data_packet,
    parse_data_packet,
)


def packets(stream: bytes, size: int = MAX_PAYLOAD, seq0: int = 1) -> list[tuple[int, int, bytes]]:
    return [(seq0 + i, off, stream[off : off + size])
            for i, off in enumerate(range(0, len(stream), size))]


def run(reasm: StreamReassembler, pkts: list[tuple[int, int, bytes]]) -> list[RawFrame]:
    out: list[RawFrame] = []
    for seq, bc, payload in pkts:
        out += reasm.push_datagram(encode_data_packet(seq, bc, payload))
    return out + reasm.finish()


@given(seq=st.integers(0, 2**32 - 1), bc=st.integers(0, 2**47 - 1).map(lambda x: 2 * x),
       n=st.integers(1, MAX_PAYLOAD // 2).map(lambda x: 2 * x))
def test_parse_round_trip(seq: int, bc: int, n: int) -> None:
    payload = bytes(range(256)) * (n // 256) + bytes(n % 256)
    s, b, p = parse_data_packet(encode_data_packet(seq, bc, payload))
    assert (s, b, bytes(p)) == (seq, bc, payload)


@given(st.binary(max_size=1600))
def test_parser_never_crashes(data: bytes) -> None:
    try:
        _seq, bc, payload = parse_data_packet(data)
    except PacketError:
        return
    assert 0 < len(payload) <= MAX_PAYLOAD and len(payload) % 2 == 0 and bc % 2 == 0
    assert len(data) == 10 + len(payload)


@pytest.mark.parametrize("data,msg", [
    (b"\0" * 10, "no payload"),
    (b"\0" * (11 + MAX_PAYLOAD), "exceeds"),
    (b"\0" * 13, "whole int16"),
    (b"\0" * 4 + b"\x01" + b"\0" * 7, "odd"),
])
def test_impossible_packets(data: bytes, msg: str) -> None:
    with pytest.raises(PacketError, match=msg):
        parse_data_packet(data)


def test_in_order_stream_frames_not_multiple_of_payload() -> None:
    F = 5000  # not a multiple of 1456: boundaries fall inside packets
    stream = np.random.default_rng(0).integers(0, 256, 7 * F, dtype=np.uint8).tobytes()
    reasm = StreamReassembler(F)
    frames = run(reasm, packets(stream))
    assert [f.index for f in frames] == list(range(7))
    assert b"".join(f.data for f in frames) == stream
    assert all(f.complete and f.zero_filled_bytes == 0 for f in frames)
    assert reasm.stats.frames_complete == 7 and reasm.stats.lost_bytes == 0


def test_loss_zero_fills_and_boundaries_hold() -> None:
    F = 4000
    stream = np.random.default_rng(1).integers(1, 256, 6 * F, dtype=np.uint8).tobytes()
    pkts = packets(stream)
    lost = pkts.pop(5)  # bytes 7280..8735 span frames 1 and 2
    reasm = StreamReassembler(F, window_packets=4)
    frames = run(reasm, pkts)
    assert [f.index for f in frames] == list(range(6))
    expect = bytearray(stream)
    expect[lost[1] : lost[1] + len(lost[2])] = bytes(len(lost[2]))
    assert b"".join(f.data for f in frames) == bytes(expect)
    assert [f.zero_filled_bytes for f in frames] == [0, 8000 - 7280, 8736 - 8000, 0, 0, 0]
    assert reasm.stats.lost_packets == 1 and reasm.stats.lost_bytes == MAX_PAYLOAD
    assert reasm.stats.frames_flagged == 2 and reasm.stats.frames_complete == 4


def test_late_packet_after_window_is_dropped() -> None:
    F = 3000
    stream = bytes(range(256)) * 40
    pkts = packets(stream[: 3 * F])
    late = pkts.pop(1)
    reasm = StreamReassembler(F, window_packets=2)
    out = run(reasm, [*pkts[:4], late, *pkts[4:]])
    assert reasm.stats.late == 1 and reasm.stats.lost_packets == 1
    assert sum(f.zero_filled_bytes for f in out) == len(late[2])


def test_corrupt_byte_count_resyncs_on_frame_boundary() -> None:
    F = 2912  # two packets per frame
    stream = bytes(range(250)) * 100
    pkts = packets(stream[: 4 * F])
    reasm = StreamReassembler(F, window_packets=0, max_gap_bytes=4 * F)
    jump = 1000 * F + 1456
    extra = [(pkts[-1][0] + 1 + i, jump + i * 1456, stream[:1456]) for i in range(4)]
    frames = run(reasm, pkts + extra)
    assert [f.index for f in frames] == [0, 1, 2, 3, 1000, 1001, 1002]
    assert reasm.stats.resyncs == 1 and reasm.stats.frames_skipped == 996
    assert frames[4].zero_filled_bytes == 1456  # head of frame 1000 before the packet
    assert frames[5].complete and frames[5].zero_filled_bytes == 0
    assert not frames[6].complete  # stream ended half way into frame 1002
    assert frames[6].zero_filled_bytes == 1456


def test_invalid_datagrams_are_counted() -> None:
    reasm = StreamReassembler(1000)
    assert reasm.push_datagram(b"\0" * 5) == []
    assert reasm.stats.invalid == 1


@settings(max_examples=60, deadline=None)
@given(
    frame_bytes=st.integers(200, 9000).map(lambda x: 2 * x),
    n_frames=st.integers(1, 6),
    payload=st.sampled_from([MAX_PAYLOAD, 1024, 48]),
    data=st.data(),
)
def test_injected_impairments_exact_accounting(frame_bytes: int, n_frames: int, payload: int,
                                               data: st.DataObject) -> None:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32)))
    stream = rng.integers(1, 256, n_frames * frame_bytes, dtype=np.uint8).tobytes()
    pkts = packets(stream, payload)
    window = 8
    # never drop the last packet: a lost tail is indistinguishable from a short stream
    drop = set(data.draw(st.lists(st.integers(0, len(pkts) - 2), max_size=4))) if len(pkts) > 1 \
        else set()
    dup = set(data.draw(st.lists(st.integers(0, len(pkts) - 1), max_size=4))) - drop
    sent = []
    for i, p in enumerate(pkts):
        if i in drop:
            continue
        sent.append(p)
        if i in dup:
            sent.append(p)
    # reorder: swap neighbours a few times (displacement < window)
    for _ in range(data.draw(st.integers(0, 5))):
        if len(sent) > 2:
            j = int(rng.integers(0, len(sent) - 1))
            sent[j], sent[j + 1] = sent[j + 1], sent[j]
    reasm = StreamReassembler(frame_bytes, window_packets=window)
    frames = run(reasm, sent)
    expect = bytearray(stream)
    for i in drop:
        _, bc, chunk = pkts[i]
        expect[bc : bc + len(chunk)] = bytes(len(chunk))
    assert [f.index for f in frames] == list(range(n_frames))
    assert b"".join(f.data for f in frames) == bytes(expect)
    s = reasm.stats
    assert s.lost_packets == len(drop)
    assert s.lost_bytes == sum(len(pkts[i][2]) for i in drop)
    assert s.duplicates == len(dup) and s.late == 0
    assert s.packets == len(pkts) - len(drop)
    for f in frames:
        lo, hi = f.index * frame_bytes, (f.index + 1) * frame_bytes
        z = sum(max(0, min(hi, pkts[i][1] + len(pkts[i][2])) - max(lo, pkts[i][1])) for i in drop)
        assert f.zero_filled_bytes == z
    assert s.frames_flagged == sum(f.zero_filled_bytes > 0 for f in frames)
