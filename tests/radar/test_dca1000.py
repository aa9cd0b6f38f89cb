"""DCA1000 control protocol and data path against the emulator, over real loopback UDP."""

from __future__ import annotations

import time

import numpy as np
import pytest

from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.dca1000 import (
    Cmd,
    Dca1000Control,
    Dca1000Error,
    FpgaConfig,
    encode_command,
    packet_config_payload,
)
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import cube_shape, encode_frame
from onboard_agent.radar.receiver import Dca1000Receiver, RawFrame, encode_data_packet
from onboard_agent.sim.radar.dca1000_emulator import Dca1000Emulator, Impairments

LOOP = ("127.0.0.1", 0)
RADAR = load_profile("40hz").front


def test_wire_bytes_match_reference() -> None:
    assert encode_command(Cmd.SYSTEM_CONNECT).hex(" ") == "5a a5 09 00 00 00 aa ee"
    assert (encode_command(Cmd.CONFIG_FPGA_GEN, FpgaConfig().payload()).hex(" ")
            == "5a a5 03 00 06 00 01 02 01 02 03 1e aa ee")
    assert (encode_command(Cmd.CONFIG_PACKET_DATA, packet_config_payload(1470, 25)).hex(" ")
            == "5a a5 0b 00 06 00 be 05 35 0c 00 00 aa ee")


def test_payload_limits() -> None:
    with pytest.raises(Dca1000Error, match="packet_size 2000"):
        packet_config_payload(2000)
    with pytest.raises(Dca1000Error, match="delay 1 us"):
        packet_config_payload(1470, 1)
    with pytest.raises(Dca1000Error, match="adc_bits 10"):
        FpgaConfig(adc_bits=10).payload()


def test_bring_up_and_refusals() -> None:
    with Dca1000Emulator(data_dest=("127.0.0.1", 9)) as emu, \
            Dca1000Control(fpga=emu.config_address, bind=LOOP, timeout_s=0.5) as ctl:
        with pytest.raises(Dca1000Error, match="refused RECORD_START"):
            ctl.record_start()  # FPGA not configured yet
        assert ctl.bring_up(FpgaConfig(adc_bits=14), packet_delay_us=5) == (2, 8, False)
        assert emu.fpga_config == FpgaConfig(adc_bits=14)
        assert emu.packet_size == 1470 and emu.packet_delay_us == 5.0
        ctl.record_start()
        assert emu.recording
        ctl.record_stop()
        assert not emu.recording


def test_dead_card_times_out_with_a_clear_error() -> None:
    with Dca1000Emulator(data_dest=("127.0.0.1", 9), mute=True) as emu, \
            Dca1000Control(fpga=emu.config_address, bind=LOOP, timeout_s=0.05,
                           retries=1) as ctl, \
            pytest.raises(Dca1000Error, match=r"did not answer SYSTEM_CONNECT \(2 tries"):
        ctl.connect()


def _frames(n: int, seed: int = 0) -> tuple[list[np.ndarray], list[bytes]]:
    rng = np.random.default_rng(seed)
    shape = cube_shape(RADAR)
    asm = CubeAssembler(RADAR)
    cubes = [asm.to_adc(rng.normal(0, 300, shape) + 1j * rng.normal(0, 300, shape))
             for _ in range(n)]
    return cubes, [encode_frame(c, RADAR) for c in cubes]


def _collect(rx: Dca1000Receiver) -> list[RawFrame]:
    out = []
    while (f := rx.frames.get(timeout=5)) is not None:
        out.append(f)
    return out


Streamed = tuple[list[RawFrame], Dca1000Emulator, Dca1000Receiver, list[bytes], list[np.ndarray]]


def _stream(n: int, imp: Impairments, period: float | None) -> Streamed:
    cubes, raws = _frames(n)
    rx = Dca1000Receiver(RADAR.bytes_per_frame, bind=LOOP, queue_frames=n + 2).start()
    emu = Dca1000Emulator(data_dest=rx.address, frames=lambda k: raws[k], frame_period_s=period,
                          num_frames=n, impairments=imp).start()
    try:
        with Dca1000Control(fpga=emu.config_address, bind=LOOP, timeout_s=0.5) as ctl:
            ctl.bring_up(FpgaConfig())
            ctl.record_start()
            assert emu.streaming_done.wait(10)
            ctl.record_stop()
    finally:
        emu.close()
        rx.stop()
    return _collect(rx), emu, rx, raws, cubes


def test_clean_stream_gives_identical_cubes() -> None:
    t0 = time.perf_counter()
    frames, emu, rx, raws, cubes = _stream(12, Impairments(), period=0.002)
    asm = CubeAssembler(RADAR)
    assert [f.index for f in frames] == list(range(12))
    # each frame is stamped when its last byte arrived: the agent's latency starts there
    stamps = [f.t_complete for f in frames]
    assert all(s is not None for s in stamps)
    assert t0 < stamps[0] and stamps == sorted(stamps) and stamps[-1] < time.perf_counter()
    for f, raw, adc in zip(frames, raws, cubes, strict=True):
        assert f.data == raw and f.complete and f.zero_filled_bytes == 0
        assert np.array_equal(asm.frame(f).cube, asm.calibrate(adc))
    assert rx.stats.packets == emu.counters.packets_sent
    assert rx.stats.frames_complete == 12 and rx.stats.lost_packets == 0


def test_impaired_stream_exact_accounting() -> None:
    imp = Impairments(loss=0.02, duplicate=0.02, reorder=0.05, jitter_s=0.001, seed=7)
    frames, emu, rx, raws, _ = _stream(20, imp, period=0.002)
    c, s = emu.counters, rx.stats
    assert c.packets_dropped > 0 and c.packets_duplicated > 0 and c.packets_reordered > 0
    assert s.lost_packets == c.packets_dropped
    assert s.duplicates == c.packets_duplicated
    assert s.reordered == c.packets_reordered
    assert s.late == 0
    assert [f.index for f in frames] == list(range(20))  # boundaries never drift
    payload = 1456
    for f, raw in zip(frames, raws, strict=True):
        # every byte is either the original or a zero-filled hole of lost packets
        a = np.frombuffer(f.data, np.uint8)
        b = np.frombuffer(raw, np.uint8)
        diff = a != b
        assert not a[diff].any()
        assert f.zero_filled_bytes == 0 or f.zero_filled_bytes <= 2 * payload * c.packets_dropped
    assert sum(f.zero_filled_bytes for f in frames) == s.lost_bytes
    assert s.lost_bytes == payload * c.packets_dropped
    assert s.frames_flagged == sum(f.zero_filled_bytes > 0 for f in frames) > 0


@pytest.mark.slow
def test_soak_impaired_stream_exact_accounting() -> None:
    imp = Impairments(loss=0.005, duplicate=0.005, reorder=0.01, jitter_s=0.0005, seed=11)
    frames, emu, rx, raws, _ = _stream(150, imp, period=0.004)
    c, s = emu.counters, rx.stats
    assert [f.index for f in frames] == list(range(150))
    assert (s.lost_packets, s.duplicates, s.reordered, s.late) == (
        c.packets_dropped, c.packets_duplicated, c.packets_reordered, 0)
    assert s.lost_bytes == 1456 * c.packets_dropped == sum(f.zero_filled_bytes for f in frames)
    for f, raw in zip(frames, raws, strict=True):
        if not f.zero_filled_bytes:
            assert f.data == raw


def test_slow_consumer_drops_oldest_frames_not_packets() -> None:
    import socket
    import time

    frame_bytes = 2912
    rx = Dca1000Receiver(frame_bytes, bind=LOOP, queue_frames=3).start()
    stream = bytes(range(256)) * (6 * frame_bytes // 256 + 1)
    stream = stream[: 6 * frame_bytes]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for i, off in enumerate(range(0, len(stream), 1456)):
            tx.sendto(encode_data_packet(i + 1, off, stream[off : off + 1456]), rx.address)
    time.sleep(0.2)
    rx.stop()
    frames = _collect(rx)
    assert rx.stats.packets == 12 and rx.stats.frames_complete == 6
    # 3 slots: the newest two frames plus the end marker survive
    assert [f.index for f in frames] == [4, 5]
    assert rx.stats.frames_dropped == 4
