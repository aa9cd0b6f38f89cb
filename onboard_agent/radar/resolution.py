"""Comparing two chirp designs at the resolution TI's firmware and tools work with.

Two values of a cfg field are the same setting when the firmware programs the same code for
them, or when one is the other written with the three decimals TI's tools (mmWave Visualizer,
SensingEstimator) print: ``frameCfg ... 66.667`` and ``66.66666666666667`` are one 15 Hz
frame. Firmware codes (docs/profiles.md, Limits checked), each rounded down by the CLI:

| field | unit | LSB |
|---|---|---|
| startFreq | GHz | board ``start_freq_lsb_hz`` (40.233 Hz on 60 GHz parts) |
| idleTime, adcStartTime, rampEndTime | us | 10 ns |
| freqSlopeConst | MHz/us | board ``slope_lsb_khz_us`` (36.21 kHz/us on 60 GHz parts) |
| digOutSampleRate | ksps | 1 ksps |
| framePeriodicity | ms | 5 ns |

Integer and categorical fields (samples, masks, loops, ADC format, board) must be equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from onboard_agent.radar.chirp import RadarConfig

TOOL_DECIMALS = 3  # TI's tools write floats with three decimals
_TOOL_HALF_STEP = 0.5 * 10.0**-TOOL_DECIMALS
_EPS = 1e-9  # in LSB units: a value written exactly on a code stays on it


@dataclass(frozen=True)
class Resolution:
    """One float field's firmware LSB, in the field's own cfg unit."""

    unit: str
    lsb: float

    def code(self, value: float) -> int:
        """The firmware code of ``value`` (the CLI rounds down to the LSB)."""
        return math.floor(value / self.lsb + _EPS)

    def same(self, a: float, b: float) -> bool:
        """True when ``a`` and ``b`` program the same code or differ by the tools' rounding."""
        return self.code(a) == self.code(b) or abs(a - b) <= _TOOL_HALF_STEP * (1 + 1e-9)


def resolutions(radar: RadarConfig) -> dict[str, Resolution]:
    """The firmware LSB of each float field of ``radar`` on its board."""
    board = radar.board_spec
    return {
        "start_freq_ghz": Resolution("GHz", board.start_freq_lsb_hz * 1e-9),
        "idle_us": Resolution("us", 0.01),
        "adc_start_us": Resolution("us", 0.01),
        "ramp_end_us": Resolution("us", 0.01),
        "slope_mhz_us": Resolution("MHz/us", board.slope_lsb_khz_us * 1e-3),
        "sample_rate_ksps": Resolution("ksps", 1.0),
        "frame_period_ms": Resolution("ms", 5e-6),
    }


def field_differences(want: RadarConfig, got: RadarConfig, names: tuple[str, ...],
                      got_label: str, want_label: str) -> list[str]:
    """One message per field of ``names`` in which ``got`` is a different setting from
    ``want``, naming both values and the resolution they were compared at."""
    res = resolutions(want)
    out = []
    for name in names:
        a, b = getattr(want, name), getattr(got, name)
        r = res.get(name)
        if r is not None:
            if not r.same(float(a), float(b)):
                out.append(
                    f"{name} {b:.10g} {r.unit} ({got_label}) != {a:.10g} {r.unit} ({want_label}); "
                    f"compared at the firmware LSB {r.lsb:.6g} {r.unit} and TI's "
                    f"{TOOL_DECIMALS} decimals"
                )
        elif a != b:
            out.append(f"{name} {b!r} ({got_label}) != {a!r} ({want_label})")
    return out
