"""Raw ADC sample layout of the DCA1000 LVDS stream (xWR16/18/68xx, 2 lanes), both directions.

One frame of raw data is int16 little-endian words in the order the radar streams them over
LVDS with the HSI header off (docs/radar-io.md, Supported raw formats):
loop -> TX slot (chirpCfg order) -> enabled RX (ascending) -> samples. Complex formats
(complex1x, complex2x) send each RX block as groups of four words covering samples
(2k, 2k+1): ``[A(2k) A(2k+1) B(2k) B(2k+1)]`` with A = Q, B = I when adcbufCfg SampleSwap is 1
(``iq_swap``, the SDK setting) and A = I, B = Q when it is 0. Real format sends one word per
sample in time order.

12- and 14-bit ADC modes carry two's-complement values in the low bits of each 16-bit word;
decoding sign-extends them, encoding saturates to the ``adc_bits`` range and masks.

The cube order is ``(loops, num_tx * num_rx, samples)`` with virtual channel
``slot * num_rx + rx`` (architecture.md 4.1), which is exactly the stream order, so no transpose
is needed besides the I/Q interleave. Values are raw ADC codes: no sign flips, no calibration
(those are applied by :mod:`onboard_agent.radar.cube`).
"""

from __future__ import annotations

import numpy as np

from onboard_agent.errors import UserError
from onboard_agent.radar.chirp import RadarConfig


class RawFormatError(UserError):
    """Raw bytes that do not fit the configuration (wrong size, odd sample count...)."""


def cube_shape(radar: RadarConfig) -> tuple[int, int, int]:
    """(loops, virtual channels, samples) of one frame."""
    return (radar.loops_per_frame, radar.num_virtual, radar.samples)


def adc_limits(bits: int) -> tuple[int, int]:
    """Smallest and largest two's-complement code of a ``bits``-bit ADC."""
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


def _check_layout(radar: RadarConfig) -> None:
    if radar.is_complex and radar.samples % 2:
        raise RawFormatError(
            f"profileCfg numAdcSamples: {radar.samples} is odd; the 2-lane complex LVDS layout "
            "packs samples in pairs and needs an even count"
        )


def _to_codes(values: np.ndarray, bits: int) -> np.ndarray:
    """Round and saturate to the ADC range, then pack into 16-bit words (low ``bits`` bits)."""
    lo, hi = adc_limits(bits)
    codes = np.clip(np.rint(values), lo, hi).astype(np.int16)
    if bits == 16:
        return codes
    mask = np.int16((1 << bits) - 1)
    return codes & mask


def _from_codes(words: np.ndarray, bits: int) -> np.ndarray:
    """Sign-extend ``bits``-bit codes held in 16-bit words; returns int16."""
    if bits == 16:
        return words
    shift = 16 - bits
    return (words.astype(np.int16) << shift) >> shift


def encode_frame(cube_adc: np.ndarray, radar: RadarConfig) -> bytes:
    """One frame's ADC values -> the raw LVDS byte stream (int16 little-endian).

    ``cube_adc``: shape (loops, num_virtual, samples) in cube order; complex for
    complex1x/complex2x (the real part is I, the imaginary part Q), real-valued (or complex
    with the imaginary part ignored) for the real format. Values are rounded to the nearest
    integer and saturated to the ``adc_bits`` range. Returns ``radar.bytes_per_frame`` bytes.
    """
    _check_layout(radar)
    shape = cube_shape(radar)
    arr = np.asarray(cube_adc)
    if arr.shape != shape:
        raise RawFormatError(
            f"cube shape {arr.shape} does not match the cfg: (loops, virtual, samples) = {shape}"
        )
    bits = radar.adc_bits
    if not radar.is_complex:
        words = _to_codes(np.real(arr), bits)
        return words.astype("<i2", copy=False).tobytes()
    i = _to_codes(np.real(arr), bits).reshape(*shape[:2], shape[2] // 2, 2)
    q = _to_codes(np.imag(arr), bits).reshape(*shape[:2], shape[2] // 2, 2)
    a, b = (q, i) if radar.iq_swap else (i, q)
    out = np.empty((*shape[:2], shape[2] // 2, 4), dtype="<i2")
    out[..., 0:2] = a
    out[..., 2:4] = b
    return out.tobytes()


RawBytes = bytes | bytearray | memoryview | np.ndarray


def frame_words(raw: RawBytes, radar: RadarConfig) -> np.ndarray:
    """The raw LVDS bytes of one frame as its int16 words (a view, not yet sign-extended).

    ``raw`` holds exactly ``radar.bytes_per_frame`` bytes (or that many bytes as a uint8 /
    int16 array); anything else is a :class:`RawFormatError` naming both sizes.
    """
    _check_layout(radar)
    if isinstance(raw, np.ndarray):
        words = raw.view("<i2") if raw.dtype != np.int16 else raw
        words = words.reshape(-1)
    else:
        if len(raw) % 2:
            raise RawFormatError(f"raw frame has an odd number of bytes ({len(raw)})")
        words = np.frombuffer(raw, dtype="<i2")
    if words.size * 2 != radar.bytes_per_frame:
        raise RawFormatError(
            f"raw frame is {words.size * 2} bytes, the cfg gives {radar.bytes_per_frame} bytes "
            f"per frame ({radar.loops_per_frame} loops x {radar.num_tx} chirps x "
            f"{radar.num_rx} RX x {radar.samples} samples x {radar.bytes_per_sample} B)"
        )
    return words


def decode_frame(raw: RawBytes, radar: RadarConfig) -> np.ndarray:
    """The raw LVDS bytes of one frame -> complex64 cube (loops, num_virtual, samples).

    ``raw`` as for :func:`frame_words`. Values are raw ADC codes (sign-extended for
    12/14-bit), I + jQ; the real format gives a zero imaginary part.
    """
    words = frame_words(raw, radar)
    words = _from_codes(words, radar.adc_bits)
    shape = cube_shape(radar)
    if not radar.is_complex:
        return words.reshape(shape).astype(np.complex64)
    g = words.reshape(*shape[:2], shape[2] // 2, 4)
    a, b = g[..., 0:2], g[..., 2:4]
    i, q = (b, a) if radar.iq_swap else (a, b)
    out = np.empty((*shape[:2], shape[2] // 2, 2), dtype=np.complex64)
    out.real = i
    out.imag = q
    return out.reshape(shape)


def scale_frame(raw: RawBytes, radar: RadarConfig, gain_db: float) -> bytes:
    """The frame as the same unit would deliver it with ``gain_db`` more receive gain: every
    I and Q code multiplied by ``10 ** (gain_db / 20)``, rounded and saturated to the
    ``adc_bits`` range, in the same byte layout (what the level tests and ``batmobility
    evaluate level`` feed the pipelines)."""
    codes = _from_codes(frame_words(raw, radar), radar.adc_bits).astype(np.float32)
    scaled = _to_codes(codes * np.float32(10.0 ** (gain_db / 20.0)), radar.adc_bits)
    return scaled.astype("<i2").tobytes()
