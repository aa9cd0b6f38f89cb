"""Chirp designs compared at TI's resolution: firmware LSBs and the tools' three decimals."""

from __future__ import annotations

import pytest

from onboard_agent.radar.cfg import cfg_text, parse_cfg, radar_config_from_cfg
from onboard_agent.radar.profile import load_profile
from onboard_agent.radar.resolution import Resolution, resolutions
from onboard_agent.runtime.pipeline import stream_mismatch


def _with_frame_period(text: str, period: str) -> str:
    lines = []
    for line in text.splitlines():
        if line.startswith("frameCfg "):
            args = line.split()
            args[5] = period
            line = " ".join(args)
        lines.append(line)
    return "\n".join(lines) + "\n"


def test_ti_three_decimal_frame_period_matches_its_profile() -> None:
    """Regression (issue 22): a cfg written by TI's visualizer (66.667 ms) was refused."""
    p = load_profile("15hz")
    text = _with_frame_period(cfg_text(p.down), "66.667")
    stream = radar_config_from_cfg(parse_cfg(text))
    assert stream.frame_period_ms == 66.667
    assert stream_mismatch(p, "down", stream) == []


@pytest.mark.parametrize("period", ["66.67", "66.7", "66.666"])
def test_a_different_frame_period_is_refused_with_the_resolution(period: str) -> None:
    p = load_profile("15hz")
    stream = radar_config_from_cfg(parse_cfg(_with_frame_period(cfg_text(p.down), period)))
    (msg,) = stream_mismatch(p, "down", stream)
    assert msg.startswith(f"frame_period_ms {period} ms (stream) != 66.66666667 ms")
    assert "firmware LSB 5e-06 ms" in msg


def test_firmware_codes_round_down_to_the_lsb() -> None:
    r = resolutions(load_profile("40hz").down)
    slope = r["slope_mhz_us"]
    assert slope.lsb == pytest.approx(0.03621)
    # 60 MHz/us is code 1657 (60.000 -> 59.99997); one LSB more is another setting
    assert slope.code(60.0) == 1657
    assert slope.same(60.0, 60.0 + 0.02)  # same code
    assert not slope.same(60.0, 60.0 + 0.0363)
    idle = r["idle_us"]
    assert idle.same(210.0, 210.004)  # below 10 ns
    assert not idle.same(210.0, 210.01)
    assert Resolution("ms", 5e-6).same(33.333, 100.0 / 3.0)
    assert not Resolution("ms", 5e-6).same(33.33, 100.0 / 3.0)
