"""Radar boards: RF band, device limits for chirp design, and virtual-array geometry.

Boards are TOML files in ``configs/boards/``. Positions are in units of lambda/2 as
(row, col); the virtual channel of the chirp slot ``t`` (in ``tx_order``) and RX ``r`` has
cube index ``t * num_rx + r`` and position ``tx_positions[tx] + rx_positions[r]``, where
``tx`` is the physical TX the slot's chirpCfg mask selects (architecture.md 4.1 / 4.2).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard_agent.errors import ConfigError
from onboard_agent.names import is_name
from onboard_agent.paths import BOARDS
from onboard_agent.tomlio import load_model, read_toml


class Board(BaseModel):
    """A TI radar evaluation board and the silicon limits that matter for chirp design."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str
    description: str = ""
    platform: str = Field(description="TI platform string written in cfg headers, e.g. xWR68xx")
    band_ghz: tuple[float, float] = Field(description="RF band [low, high] in GHz")
    max_sweep_ghz: float = Field(gt=0, description="max continuous RF sweep, GHz")
    max_slope_mhz_us: float = Field(gt=0, description="max |freqSlopeConst|, MHz/us")
    slope_lsb_khz_us: float = Field(gt=0, description="freqSlopeConst LSB, kHz/us")
    start_freq_lsb_hz: float = Field(gt=0, description="startFreq LSB, Hz")
    max_sample_rate_ksps_complex: float = Field(gt=0)
    max_sample_rate_ksps_real: float = Field(gt=0)
    min_sample_rate_ksps: float = Field(gt=0)
    max_if_bandwidth_mhz: float = Field(gt=0)
    num_tx: int = Field(ge=1, le=3)
    num_rx: int = Field(ge=1, le=4)
    adc_buffer_complex_samples: int = Field(
        gt=0, description="max complex samples per chirp with all RX enabled"
    )
    max_loops: int = Field(gt=0)
    max_chirps: int = Field(gt=0)
    max_frames: int = Field(gt=0)
    min_interframe_us: float = Field(ge=0)
    min_frame_period_ms: float = Field(gt=0)
    max_frame_period_ms: float = Field(gt=0)
    lvds_lanes: int = Field(ge=1, le=4)
    lvds_lane_mbps: float = Field(gt=0)
    max_tx_backoff_db: int = Field(ge=0)
    rx_gain_db: tuple[int, int]
    max_duty_cycle: float = Field(gt=0, le=1)
    min_idle_us: list[tuple[float, float]] = Field(
        description="[[sweep_ghz_upper, idle_us], ...] ascending"
    )
    tx_positions: list[tuple[int, int]]
    rx_positions: list[tuple[int, int]]
    rx_phase_flip: list[int] = Field(default_factory=list)
    tx_order: list[int] = Field(description="chirpCfg TX masks, in slot order, of the layout")
    azimuth_flip: bool = False

    @model_validator(mode="after")
    def _check(self) -> Board:
        if len(self.tx_positions) != self.num_tx:
            raise ValueError(f"tx_positions has {len(self.tx_positions)} entries, num_tx is "
                             f"{self.num_tx}")
        if len(self.rx_positions) != self.num_rx:
            raise ValueError(f"rx_positions has {len(self.rx_positions)} entries, num_rx is "
                             f"{self.num_rx}")
        for r in self.rx_phase_flip:
            if not 0 <= r < self.num_rx:
                raise ValueError(f"rx_phase_flip: RX {r} outside 0..{self.num_rx - 1}")
        for m in self.tx_order:
            if m not in (1, 2, 4) or m.bit_length() > self.num_tx:
                raise ValueError(f"tx_order: mask {m} is not a single TX of this board")
        return self

    @property
    def band_width_ghz(self) -> float:
        return self.band_ghz[1] - self.band_ghz[0]

    def min_idle_for_sweep(self, sweep_ghz: float) -> float:
        """Minimum idle time (us) for a chirp that sweeps ``sweep_ghz`` GHz."""
        for upper, idle in self.min_idle_us:
            if sweep_ghz <= upper:
                return idle
        return self.min_idle_us[-1][1]

    def virtual_positions(self, tx_masks: list[int] | None = None) -> np.ndarray:
        """(row, col) of each virtual channel, lambda/2 units, shape (slots * num_rx, 2).

        ``tx_masks`` is the chirp order (chirpCfg TX masks per slot); the board's own
        ``tx_order`` by default.
        """
        masks = self.tx_order if tx_masks is None else tx_masks
        out = []
        for m in masks:
            tx = m.bit_length() - 1
            for r in range(self.num_rx):
                tr, tc = self.tx_positions[tx]
                rr, rc = self.rx_positions[r]
                out.append((tr + rr, tc + rc))
        return np.asarray(out, dtype=np.int64)

    def rx_phase_signs(self) -> np.ndarray:
        """Per-RX sign (+1 / -1) the board applies to raw samples; shape (num_rx,)."""
        s = np.ones(self.num_rx, dtype=np.float32)
        s[self.rx_phase_flip] = -1.0
        return s


def available_boards() -> list[str]:
    """The shipped boards: the registry every board name is looked up in."""
    return sorted(p.stem for p in BOARDS.glob("*.toml") if is_name(p.stem))


def unknown_board(name: object) -> str:
    """The message for a board name that is not in the registry."""
    return f"unknown board {str(name)[:80]!r}; known boards: {', '.join(available_boards())}"


@cache
def load_board(name: str) -> Board:
    """Load the shipped board ``name`` (``configs/boards/<name>.toml``).

    The name is looked up in :func:`available_boards` first, so no string ever becomes a
    path of its own (an absolute or ``..`` name is simply unknown).
    """
    if name not in available_boards():
        raise ConfigError(unknown_board(name))
    path = BOARDS / f"{name}.toml"
    board = load_model(Board, read_toml(path), str(path))
    if board.name != name:
        raise ConfigError(f"name {board.name!r} does not match the file name", str(path))
    return board
