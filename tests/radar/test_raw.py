"""Raw LVDS sample layout: known words, bit-exact round trips for every format and IQ order."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.raw import (
    RawFormatError,
    adc_limits,
    cube_shape,
    decode_frame,
    encode_frame,
)

BASE = load_profile("30hz").down


def small(**kw: object):
    fields = {"loops_per_frame": 3, "samples": 8, **kw}
    return BASE.model_copy(update=fields)


def test_q_first_words_match_reference_rule() -> None:
    # SDK sampleSwap=1: s[2k] = d[4k+2] + j d[4k], s[2k+1] = d[4k+3] + j d[4k+1] (docs/radar-io.md)
    r = small(iq_swap=True)
    words = np.arange(r.bytes_per_frame // 2, dtype=np.int16) - 1000
    cube = decode_frame(words.tobytes(), r)
    d = words.astype(np.float32)
    assert cube[0, 0, 0] == d[2] + 1j * d[0]
    assert cube[0, 0, 1] == d[3] + 1j * d[1]
    assert cube[0, 0, 2] == d[6] + 1j * d[4]
    # second RX of the first chirp follows after samples*2 words
    n = r.samples * 2
    assert cube[0, 1, 0] == d[n + 2] + 1j * d[n]
    # second loop starts after num_tx*num_rx*samples*2 words
    m = r.num_virtual * r.samples * 2
    assert cube[1, 0, 1] == d[m + 3] + 1j * d[m + 1]


def test_i_first_words() -> None:
    r = small(iq_swap=False)
    words = np.arange(r.bytes_per_frame // 2, dtype=np.int16)
    cube = decode_frame(words.tobytes(), r)
    assert cube[0, 0, 0] == 0 + 2j
    assert cube[0, 0, 1] == 1 + 3j


def test_real_format_is_sequential() -> None:
    r = small(adc_format="real")
    words = (np.arange(r.bytes_per_frame // 2) % 30000).astype(np.int16)
    cube = decode_frame(words.tobytes(), r)
    assert cube.shape == cube_shape(r)
    assert np.array_equal(cube.real.reshape(-1), words.astype(np.float32))
    assert not cube.imag.any()


@settings(max_examples=40, deadline=None)
@given(
    fmt=st.sampled_from(["complex1x", "complex2x", "real"]),
    swap=st.booleans(),
    bits=st.sampled_from([12, 14, 16]),
    loops=st.integers(1, 4),
    half=st.integers(1, 8),
    seed=st.integers(0, 2**31),
)
def test_round_trip_bit_exact(fmt: str, swap: bool, bits: int, loops: int, half: int,
                              seed: int) -> None:
    r = small(adc_format=fmt, iq_swap=swap, adc_bits=bits, loops_per_frame=loops,
              samples=2 * half)
    lo, hi = adc_limits(bits)
    rng = np.random.default_rng(seed)
    shape = cube_shape(r)
    re = rng.integers(lo, hi + 1, shape)
    im = rng.integers(lo, hi + 1, shape) if r.is_complex else np.zeros(shape)
    cube = (re + 1j * im).astype(np.complex64)
    raw = encode_frame(cube, r)
    assert len(raw) == r.bytes_per_frame
    assert np.array_equal(decode_frame(raw, r), cube)
    assert np.array_equal(decode_frame(np.frombuffer(raw, np.uint8), r), cube)


def test_saturation_and_rounding() -> None:
    r = small(adc_bits=12)
    cube = np.zeros(cube_shape(r), np.complex64)
    cube[0, 0, 0] = 5000.4 - 9000j
    cube[0, 0, 1] = 2.6 + 0.4j
    out = decode_frame(encode_frame(cube, r), r)
    assert out[0, 0, 0] == 2047 - 2048j
    assert out[0, 0, 1] == 3 + 0j


def test_swap_changes_the_stream() -> None:
    rng = np.random.default_rng(1)
    a, b = small(iq_swap=True), small(iq_swap=False)
    cube = (rng.integers(-99, 99, cube_shape(a)) + 1j * rng.integers(-99, 99, cube_shape(a)))
    assert encode_frame(cube, a) != encode_frame(cube, b)
    # decoding with the wrong order conjugates and swaps: s -> j * conj(s)
    wrong = decode_frame(encode_frame(cube, a), b)
    assert np.allclose(wrong, 1j * np.conj(cube))


def test_bad_sizes_are_clear_errors() -> None:
    r = small()
    with pytest.raises(RawFormatError, match="bytes per frame"):
        decode_frame(b"\0" * (r.bytes_per_frame - 2), r)
    with pytest.raises(RawFormatError, match="odd number"):
        decode_frame(b"\0" * 3, r)
    with pytest.raises(RawFormatError, match="cube shape"):
        encode_frame(np.zeros((1, 2, 3)), r)
    with pytest.raises(RawFormatError, match="numAdcSamples"):
        decode_frame(b"", small(samples=7))
