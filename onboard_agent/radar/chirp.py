"""One radar's chirp and frame design, its derived quantities, and its board limits.

A :class:`RadarConfig` holds what a TI mmWave .cfg sets for the data path (profileCfg,
chirpCfg, frameCfg, channelCfg, adcCfg, adcbufCfg, compRangeBiasAndRxChanPhase). Every
derived quantity (range resolution, v_max, loop time, duty cycle, data rate...) is computed
from those fields with the formulas of docs/profiles.md (Design choices), never typed
in. :meth:`RadarConfig.problems` lists every board limit the design breaks, each message naming
the cfg field, the value and the limit.

Units: GHz, MHz/us, us, ms, ksps as in the TI CLI; derived SI quantities say their unit.
Velocities follow the TDM convention: a virtual channel is sampled once per loop
(N_tx chirps), so ``v_max = lambda / (4 T_loop)``.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, field_validator

from onboard_agent.radar.boards import Board, available_boards, load_board, unknown_board

C = 299_792_458.0  # speed of light, m/s

AdcFormat = Literal["real", "complex1x", "complex2x"]
ADC_FORMAT_CODES: dict[str, int] = {"real": 0, "complex1x": 1, "complex2x": 2}
ADC_BITS_CODES: dict[int, int] = {12: 0, 14: 1, 16: 2}
IDENTITY_PHASE_COMP: tuple[float, ...] = (1.0, 0.0) * 12


class RadarConfig(BaseModel):
    """Chirp, ADC and frame design of one radar (what its .cfg configures)."""

    # strict: "0.5" or true is not a number (an int is a float); no NaN or Infinity
    model_config = ConfigDict(
        extra="forbid", validate_assignment=True, allow_inf_nan=False, strict=True
    )

    board: str = Field(description="board name, one of configs/boards/ (radar.boards registry)")
    start_freq_ghz: float = Field(description="profileCfg startFreq, GHz")
    idle_us: float = Field(ge=0, description="profileCfg idleTime, us")
    adc_start_us: float = Field(ge=0, description="profileCfg adcStartTime, us")
    ramp_end_us: float = Field(gt=0, description="profileCfg rampEndTime, us")
    slope_mhz_us: float = Field(gt=0, le=1000.0, description="profileCfg freqSlopeConst, MHz/us "
                                "(a bound far above any board's, so derived values stay finite)")
    samples: int = Field(ge=2, description="profileCfg numAdcSamples")
    sample_rate_ksps: float = Field(gt=0, description="profileCfg digOutSampleRate, ksps")
    tx_start_us: float = Field(default=1.0, description="profileCfg txStartTime, us")
    tx_backoff_db: int = Field(default=0, ge=0, description="profileCfg txOutPower backoff, dB")
    tx_phase_shifter: int = Field(default=0, ge=0)
    hpf1: int = Field(default=0, ge=0, le=3, description="HPF1 corner code 0..3 (175..700 kHz)")
    hpf2: int = Field(default=0, ge=0, le=3, description="HPF2 corner code 0..3 (350..2800 kHz)")
    rx_gain_db: int = Field(default=30, description="profileCfg rxGain, dB")
    tx_order: list[int] = Field(description="chirpCfg txEnable mask of each chirp in a loop")
    rx_mask: int = Field(default=15, ge=1, le=15, description="channelCfg rxChannelEn")
    adc_bits: Literal[12, 14, 16] = 16
    adc_format: AdcFormat = "complex1x"
    iq_swap: bool = Field(default=True, description="adcbufCfg SampleSwap: 1 = Q in LSB (SDK)")
    loops_per_frame: int = Field(ge=1, description="frameCfg numLoops")
    frame_period_ms: float = Field(gt=0, description="frameCfg framePeriodicity, ms")
    num_frames: int = Field(default=0, ge=0, description="frameCfg numFrames, 0 = infinite")
    range_bias_m: float = Field(default=0.0, description="compRangeBiasAndRxChanPhase bias, m")
    rx_phase_comp: tuple[StrictFloat, ...] = Field(
        default=IDENTITY_PHASE_COMP,
        strict=False,  # a TOML / JSON array is a list
        description="compRangeBiasAndRxChanPhase: 12 (re, im) pairs, index TXphys*4 + RXphys",
    )
    required_range_m: float | None = Field(
        default=None, description="range the application needs (checked against IF and fs)"
    )

    @field_validator("board")
    @classmethod
    def _board(cls, v: str) -> str:
        if v not in available_boards():
            raise ValueError(unknown_board(v))
        return v

    @field_validator("tx_order")
    @classmethod
    def _tx_order(cls, v: list[int]) -> list[int]:
        if not v:
            raise ValueError("at least one chirp per loop is needed")
        for m in v:
            if m not in (1, 2, 4):
                raise ValueError(f"txEnable mask {m} must select exactly one TX (1, 2 or 4)")
        if len(set(v)) != len(v):
            raise ValueError(f"each TX may appear once per loop, got {v}")
        return v

    @field_validator("rx_phase_comp")
    @classmethod
    def _comp(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) != 24:
            raise ValueError(f"needs 24 numbers (12 re/im pairs), got {len(v)}")
        return v

    # ---- derived quantities -------------------------------------------------------------
    @property
    def board_spec(self) -> Board:
        return load_board(self.board)

    @property
    def num_tx(self) -> int:
        """Chirps (TX slots) per loop."""
        return len(self.tx_order)

    @property
    def rx_indices(self) -> list[int]:
        return [r for r in range(4) if self.rx_mask >> r & 1]

    @property
    def num_rx(self) -> int:
        return len(self.rx_indices)

    @property
    def tx_mask(self) -> int:
        """channelCfg txChannelEn: OR of the chirp masks."""
        out = 0
        for m in self.tx_order:
            out |= m
        return out

    @property
    def num_virtual(self) -> int:
        return self.num_tx * self.num_rx

    @property
    def is_complex(self) -> bool:
        return self.adc_format != "real"

    @property
    def chirp_period_us(self) -> float:
        """T_c = idle + ramp end, one TX slot (us)."""
        return self.idle_us + self.ramp_end_us

    @property
    def loop_time_us(self) -> float:
        """T_loop = N_tx * T_c (us): the sampling interval of one virtual channel."""
        return self.num_tx * self.chirp_period_us

    @property
    def adc_time_us(self) -> float:
        """ADC window T_s = N_s / f_s (us)."""
        return self.samples / (self.sample_rate_ksps / 1000.0)

    @property
    def excess_ramp_us(self) -> float:
        return self.ramp_end_us - self.adc_start_us - self.adc_time_us

    @property
    def realised_slope_mhz_us(self) -> float:
        """The slope the firmware programs: rounded down to the board's LSB (MHz/us)."""
        lsb = self.board_spec.slope_lsb_khz_us / 1000.0
        return math.floor(self.slope_mhz_us / lsb + 1e-9) * lsb

    @property
    def sweep_ghz(self) -> float:
        """RF swept over the whole ramp at the realised slope, GHz."""
        return self.realised_slope_mhz_us * self.ramp_end_us / 1000.0

    @property
    def bandwidth_ghz(self) -> float:
        """Sampled bandwidth B = S * T_s, GHz."""
        return self.slope_mhz_us * self.adc_time_us / 1000.0

    @property
    def range_resolution_m(self) -> float:
        """c / (2 B), equal to the range-bin spacing (m)."""
        return C / (2.0 * self.bandwidth_ghz * 1e9)

    @property
    def max_range_m(self) -> float:
        """Range at the top bin: f_s c / (2 S) complex1x, f_s c / (4 S) real / complex2x."""
        fs = self.sample_rate_ksps * 1e3
        s = self.slope_mhz_us * 1e12
        div = 2.0 if self.adc_format == "complex1x" else 4.0
        return fs * C / (div * s)

    @property
    def if_bandwidth_mhz(self) -> float:
        """Usable IF bandwidth: 0.9 f_s complex1x, 0.45 f_s real / complex2x (MHz)."""
        fs = self.sample_rate_ksps / 1000.0
        return 0.9 * fs if self.adc_format == "complex1x" else 0.45 * fs

    @property
    def usable_range_m(self) -> float:
        """Range of the usable IF band, limited by the board's IF bandwidth (m)."""
        f_if = min(self.if_bandwidth_mhz, self.board_spec.max_if_bandwidth_mhz) * 1e6
        return f_if * C / (2.0 * self.slope_mhz_us * 1e12)

    @property
    def center_freq_ghz(self) -> float:
        """Carrier at the centre of the ADC window, GHz."""
        return self.start_freq_ghz + self.slope_mhz_us * (
            self.adc_start_us + self.adc_time_us / 2.0
        ) / 1000.0

    @property
    def wavelength_m(self) -> float:
        return C / (self.center_freq_ghz * 1e9)

    @property
    def v_max_m_s(self) -> float:
        """Max unambiguous radial velocity per virtual channel, lambda / (4 T_loop) (m/s)."""
        return self.wavelength_m / (4.0 * self.loop_time_us * 1e-6)

    @property
    def v_res_m_s(self) -> float:
        """Velocity resolution of one frame, lambda / (2 N_loops T_loop) (m/s)."""
        return self.wavelength_m / (2.0 * self.loops_per_frame * self.loop_time_us * 1e-6)

    @property
    def active_time_ms(self) -> float:
        """Chirping time of one frame, N_loops * T_loop (ms)."""
        return self.loops_per_frame * self.loop_time_us / 1000.0

    @property
    def interframe_us(self) -> float:
        return (self.frame_period_ms - self.active_time_ms) * 1000.0

    @property
    def duty_cycle(self) -> float:
        return self.active_time_ms / self.frame_period_ms

    @property
    def bytes_per_sample(self) -> int:
        return 4 if self.is_complex else 2

    @property
    def bytes_per_chirp(self) -> int:
        return self.samples * self.num_rx * self.bytes_per_sample

    @property
    def bytes_per_frame(self) -> int:
        """F = N_s * N_rx * N_chirps * (4 complex | 2 real) bytes."""
        return self.bytes_per_chirp * self.num_tx * self.loops_per_frame

    @property
    def data_rate_mbps(self) -> float:
        return self.bytes_per_frame * 8 / (self.frame_period_ms * 1e-3) / 1e6

    @property
    def frame_rate_hz(self) -> float:
        return 1000.0 / self.frame_period_ms

    def derived(self) -> dict[str, float]:
        """The derived quantities, by name with unit suffixes (for tables and the API)."""
        return {
            "chirp_period_us": self.chirp_period_us,
            "loop_time_us": self.loop_time_us,
            "adc_time_us": self.adc_time_us,
            "sweep_ghz": self.sweep_ghz,
            "bandwidth_ghz": self.bandwidth_ghz,
            "range_resolution_m": self.range_resolution_m,
            "max_range_m": self.max_range_m,
            "usable_range_m": self.usable_range_m,
            "center_freq_ghz": self.center_freq_ghz,
            "wavelength_mm": self.wavelength_m * 1e3,
            "v_max_m_s": self.v_max_m_s,
            "v_res_m_s": self.v_res_m_s,
            "loops_per_frame": float(self.loops_per_frame),
            "active_time_ms": self.active_time_ms,
            "duty_cycle": self.duty_cycle,
            "bytes_per_frame": float(self.bytes_per_frame),
            "data_rate_mbps": self.data_rate_mbps,
        }

    # ---- limits --------------------------------------------------------------------------
    def problems(self) -> list[str]:
        """Every board limit this design breaks, one message each (empty = valid)."""
        b = self.board_spec
        p: list[str] = []
        lo, hi = b.band_ghz
        if not lo <= self.start_freq_ghz < hi:
            p.append(
                f"profileCfg startFreq: {self.start_freq_ghz:g} GHz is outside the "
                f"{lo:g}-{hi:g} GHz band of {b.name}"
            )
        if self.sweep_ghz > b.max_sweep_ghz:
            p.append(
                f"profileCfg rampEndTime: ramp end {self.ramp_end_us:g} us x slope "
                f"{self.slope_mhz_us:g} MHz/us = {self.sweep_ghz:.2f} GHz exceeds the "
                f"{b.max_sweep_ghz:g} GHz band of {b.name}"
            )
        end = self.start_freq_ghz + self.sweep_ghz
        if lo <= self.start_freq_ghz < hi and end > hi:
            p.append(
                f"profileCfg rampEndTime: the sweep {self.start_freq_ghz:g} GHz + "
                f"{self.sweep_ghz:.2f} GHz ends at {end:.2f} GHz, above the {hi:g} GHz band "
                f"edge of {b.name}"
            )
        if self.slope_mhz_us > b.max_slope_mhz_us:
            p.append(
                f"profileCfg freqSlopeConst: {self.slope_mhz_us:g} MHz/us exceeds the max "
                f"slope {b.max_slope_mhz_us:g} MHz/us of {b.name}"
            )
        fs_max = b.max_sample_rate_ksps_complex if self.is_complex else b.max_sample_rate_ksps_real
        if self.adc_format == "complex2x":
            fs_max = b.max_sample_rate_ksps_real
        if not b.min_sample_rate_ksps <= self.sample_rate_ksps <= fs_max:
            p.append(
                f"profileCfg digOutSampleRate: {self.sample_rate_ksps:g} ksps is outside "
                f"{b.min_sample_rate_ksps:g}..{fs_max:g} ksps ({self.adc_format}) of {b.name}"
            )
        if self.excess_ramp_us < 0:
            p.append(
                f"profileCfg rampEndTime: ADC start {self.adc_start_us:g} us + "
                f"{self.samples} samples / {self.sample_rate_ksps:g} ksps = "
                f"{self.adc_start_us + self.adc_time_us:.2f} us exceeds the ramp end "
                f"{self.ramp_end_us:g} us"
            )
        max_samples = b.adc_buffer_complex_samples * 4 // self.num_rx
        if not self.is_complex:
            max_samples *= 2
        if self.samples > max_samples:
            p.append(
                f"profileCfg numAdcSamples: {self.samples} exceeds the ADC buffer limit "
                f"{max_samples} for {self.num_rx} RX {self.adc_format} on {b.name}"
            )
        min_idle = b.min_idle_for_sweep(self.sweep_ghz)
        if self.idle_us < min_idle:
            p.append(
                f"profileCfg idleTime: {self.idle_us:g} us is below the minimum {min_idle:g} us "
                f"for a {self.sweep_ghz:.2f} GHz sweep on {b.name}"
            )
        glo, ghi = b.rx_gain_db
        if not glo <= self.rx_gain_db <= ghi:
            p.append(f"profileCfg rxGain: {self.rx_gain_db} dB is outside {glo}..{ghi} dB")
        if self.tx_backoff_db > b.max_tx_backoff_db:
            p.append(
                f"profileCfg txOutPower: backoff {self.tx_backoff_db} dB exceeds "
                f"{b.max_tx_backoff_db} dB"
            )
        for m in self.tx_order:
            if m.bit_length() > b.num_tx:
                p.append(f"chirpCfg txEnable: mask {m} selects a TX that {b.name} lacks")
        if self.rx_mask >> b.num_rx:
            p.append(f"channelCfg rxChannelEn: mask {self.rx_mask} selects an RX {b.name} lacks")
        if self.num_tx > b.max_chirps:
            p.append(f"chirpCfg: {self.num_tx} chirps exceed the chirp RAM of {b.max_chirps}")
        if self.loops_per_frame > b.max_loops:
            p.append(
                f"frameCfg numLoops: {self.loops_per_frame} exceeds the max {b.max_loops} loops"
            )
        if self.num_frames > b.max_frames:
            p.append(f"frameCfg numFrames: {self.num_frames} exceeds the max {b.max_frames}")
        if not b.min_frame_period_ms <= self.frame_period_ms <= b.max_frame_period_ms:
            p.append(
                f"frameCfg framePeriodicity: {self.frame_period_ms:g} ms is outside "
                f"{b.min_frame_period_ms:g}..{b.max_frame_period_ms:g} ms"
            )
        if self.interframe_us < b.min_interframe_us:
            p.append(
                f"frameCfg framePeriodicity: {self.loops_per_frame} loops x "
                f"{self.loop_time_us:g} us = {self.active_time_ms:.3f} ms of chirps leave "
                f"{self.interframe_us:.0f} us in a {self.frame_period_ms:g} ms frame, below "
                f"the {b.min_interframe_us:g} us inter-frame minimum (duty cycle "
                f"{self.duty_cycle:.0%})"
            )
        lvds_bytes_per_us = b.lvds_lanes * b.lvds_lane_mbps / 8.0
        need_us = self.bytes_per_chirp / lvds_bytes_per_us
        if need_us > self.chirp_period_us:
            p.append(
                f"profileCfg idleTime: {self.bytes_per_chirp} B per chirp need {need_us:.2f} us "
                f"on {b.lvds_lanes} LVDS lanes, longer than the {self.chirp_period_us:g} us chirp"
            )
        if self.required_range_m is not None:
            f_beat = 2.0 * self.slope_mhz_us * 1e12 * self.required_range_m / C / 1e6
            if f_beat > b.max_if_bandwidth_mhz:
                p.append(
                    f"profileCfg freqSlopeConst: {self.required_range_m:g} m at "
                    f"{self.slope_mhz_us:g} MHz/us beats at {f_beat:.2f} MHz, above the "
                    f"{b.max_if_bandwidth_mhz:g} MHz IF bandwidth of {b.name}"
                )
            elif f_beat > self.if_bandwidth_mhz:
                p.append(
                    f"profileCfg digOutSampleRate: {self.required_range_m:g} m beats at "
                    f"{f_beat:.2f} MHz, above the usable IF {self.if_bandwidth_mhz:.2f} MHz of "
                    f"{self.sample_rate_ksps:g} ksps {self.adc_format}"
                )
        return p
