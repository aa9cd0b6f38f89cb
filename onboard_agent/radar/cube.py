"""Cube assembly: raw LVDS bytes + the .cfg's RadarConfig -> :class:`RadarFrame`.

Assembly of one frame (docs/architecture.md 4.1, docs/radar-io.md, Cube assembly):

1. :func:`onboard_agent.radar.raw.decode_frame` -> raw ADC codes, cube order
   (loops, slot * num_rx + rx, samples).
2. Board RX phase flips: multiply the physical RX listed in the board's ``rx_phase_flip`` by
   -1 (the ODS board inverts RX1 and RX2).
3. compRangeBiasAndRxChanPhase: multiply virtual channel (slot, rx) by coefficient
   ``TXphys * 4 + RXphys`` where TXphys is the TX the slot's chirpCfg mask selects (the SDK
   meaning; mapping through the chirp order is the section 4.3 pitfall). Coefficients are
   used as the floats written in the cfg (not Q15-rounded), like the artifact.
4. ``azimuth_flip`` boards: mirror the virtual channels left-right (column ``c`` of the
   virtual array becomes ``c_min + c_max - c`` within the same row), so that azimuth grows to
   the right as architecture.md 4.2 fixes.

:meth:`CubeAssembler.to_adc` is the exact inverse for the simulator: a "true" physical cube
becomes the ADC codes the board would stream, so ``assemble(encode(to_adc(x)))`` equals
``x`` up to ADC rounding and saturation. The range bias is not applied to samples; it stays
in ``RadarConfig.range_bias_m`` for range estimates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard_agent.errors import ConfigError
from onboard_agent.radar import kernels
from onboard_agent.radar.boards import Board
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.raw import RawBytes, adc_limits, cube_shape, decode_frame, frame_words
from onboard_agent.radar.receiver import RawFrame


@dataclass(frozen=True)
class RadarFrame:
    """One assembled radar frame.

    ``cube``: complex64 (loops, virtual channels, samples), ADC-code scale, calibrated and in
    the array numbering of architecture.md 4.1 / 4.2. ``index``: frame number from the start of
    the capture (0-based). ``t_end_s``: end of the frame's last chirp, seconds from the start
    of frame 0 (``index * framePeriodicity + loops * loop time``). ``zero_filled_bytes``:
    bytes of this frame that were lost and replaced by zeros. ``complete``: False when the
    source ended inside this frame (the missing tail is zero-filled too).
    """

    cube: np.ndarray
    index: int
    t_end_s: float
    zero_filled_bytes: int = 0
    complete: bool = True

    @property
    def has_gaps(self) -> bool:
        """True when any byte of the frame was zero-filled (lost packets or truncation)."""
        return self.zero_filled_bytes > 0


def frame_end_time_s(radar: RadarConfig, index: int) -> float:
    """End of frame ``index``'s last chirp, s from the start of frame 0 (architecture.md 4.3)."""
    return index * radar.frame_period_ms * 1e-3 + radar.loops_per_frame * radar.loop_time_us * 1e-6


def channel_gains(radar: RadarConfig, board: Board) -> np.ndarray:
    """Complex factor of each virtual channel (before any azimuth flip), shape (num_virtual,).

    Board RX sign times the compRangeBiasAndRxChanPhase coefficient of (TXphys, RXphys).
    """
    signs = board.rx_phase_signs()
    comp = np.asarray(radar.rx_phase_comp, dtype=np.float64).reshape(12, 2)
    gains = np.empty(radar.num_virtual, dtype=np.complex128)
    for slot, mask in enumerate(radar.tx_order):
        tx = mask.bit_length() - 1
        for k, rx in enumerate(radar.rx_indices):
            re, im = comp[tx * 4 + rx]
            gains[slot * radar.num_rx + k] = signs[rx] * complex(re, im)
    return gains


def azimuth_permutation(radar: RadarConfig, board: Board) -> np.ndarray | None:
    """Channel order that mirrors the array left-right, or None when the board needs none.

    ``out[v]`` is the source channel of output channel ``v``; the permutation is its own
    inverse. A layout whose mirror image is not itself a channel set is a ConfigError.
    """
    if not board.azimuth_flip:
        return None
    all_pos = board.virtual_positions(radar.tx_order)
    keep = [s * board.num_rx + rx for s in range(radar.num_tx) for rx in radar.rx_indices]
    pos = all_pos[keep]
    c0, c1 = int(pos[:, 1].min()), int(pos[:, 1].max())
    lookup = {(int(r), int(c)): v for v, (r, c) in enumerate(pos)}
    perm = []
    for r, c in pos:
        src = lookup.get((int(r), c0 + c1 - int(c)))
        if src is None:
            raise ConfigError(
                f"azimuth_flip: board {board.name} with chirp order {radar.tx_order} and RX mask "
                f"{radar.rx_mask} has no channel at the mirror of (row {r}, col {c})"
            )
        perm.append(src)
    return np.asarray(perm, dtype=np.intp)


class CubeAssembler:
    """Turns raw frames of one RadarConfig into RadarFrames (and back, for the simulator).

    ``board`` defaults to the RadarConfig's board file (it carries the quirks).
    """

    def __init__(self, radar: RadarConfig, board: Board | None = None) -> None:
        self.radar = radar
        self.board = board if board is not None else radar.board_spec
        self.shape = cube_shape(radar)
        self._gains = channel_gains(radar, self.board).astype(np.complex64)
        self._perm = azimuth_permutation(radar, self.board)
        self._g = self._gains[:, None]
        self._trivial = bool(np.all(self._gains == 1))
        # the compiled one-pass assembly of the complex formats (the result of
        # calibrate(decode_frame(...)), see radar.kernels)
        self._fast = radar.is_complex
        if self._fast:
            self._gains_ri = np.ascontiguousarray(self._gains.view(np.float32).reshape(-1, 2))
            n_virtual = self.shape[1]
            self._perm_or_id = (self._perm if self._perm is not None
                                else np.arange(n_virtual, dtype=np.intp))
            kernels.warm_up()

    def calibrate(self, adc_cube: np.ndarray) -> np.ndarray:
        """Raw ADC cube -> calibrated cube (signs, channel compensation, azimuth flip)."""
        out = adc_cube if self._trivial else adc_cube * self._g
        if self._perm is not None:
            out = out[:, self._perm]
        return np.ascontiguousarray(out, dtype=np.complex64)

    def to_adc(self, cube: np.ndarray, saturate: bool = True) -> np.ndarray:
        """Physical cube -> the ADC codes this board and cfg stream (complex64).

        Inverse of :meth:`calibrate`; with ``saturate`` the values are rounded and clipped to
        the ``adc_bits`` range, so :func:`~onboard_agent.radar.raw.encode_frame` keeps them
        exactly. The real format keeps only the real part.
        """
        x = np.asarray(cube)
        if x.shape != self.shape:
            raise ConfigError(f"cube shape {x.shape} does not match the cfg {self.shape}")
        if self._perm is not None:
            x = x[:, self._perm]
        if np.any(self._gains == 0):
            raise ConfigError(
                "compRangeBiasAndRxChanPhase: a coefficient of an enabled channel is 0, so the "
                "simulator cannot invert it"
            )
        adc = x / self._g
        if not self.radar.is_complex:
            adc = adc.real.astype(np.complex128)
        if saturate:
            lo, hi = adc_limits(self.radar.adc_bits)
            adc = np.clip(np.rint(adc.real), lo, hi) + 1j * np.clip(np.rint(adc.imag), lo, hi)
        return adc.astype(np.complex64)

    def frame(self, raw: RawFrame) -> RadarFrame:
        """Assemble one received frame (its bytes, index and completeness travel along)."""
        return self.frame_bytes(raw.data, raw.index, raw.zero_filled_bytes, raw.complete)

    def frame_bytes(
        self, raw: RawBytes, index: int, zero_filled_bytes: int = 0, complete: bool = True
    ) -> RadarFrame:
        """Assemble one frame's raw bytes (exactly ``bytes_per_frame``)."""
        if self._fast:
            loops, channels, samples = self.shape
            words = frame_words(raw, self.radar).reshape(loops, channels, samples // 2, 4)
            cube = np.empty(self.shape, dtype=np.complex64)
            kernels.assemble_complex(words, self.radar.iq_swap, self.radar.adc_bits,
                                     self._gains_ri, self._perm_or_id, cube.view(np.float32))
        else:
            cube = self.calibrate(decode_frame(raw, self.radar))
        return RadarFrame(
            cube=cube,
            index=index,
            t_end_s=frame_end_time_s(self.radar, index),
            zero_filled_bytes=zero_filled_bytes,
            complete=complete,
        )
