"""TI .cfg parsing and export: round trips (hypothesis), comments, errors."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.errors import ConfigError
from onboard_agent.radar.cfg import cfg_text, parse_cfg, radar_config_from_cfg
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.profile import available_profiles, load_profile

DATA = Path(__file__).parent / "data"


def _same_design(a: RadarConfig, b: RadarConfig) -> bool:
    return a.model_dump(exclude={"required_range_m"}) == b.model_dump(exclude={"required_range_m"})


@pytest.mark.parametrize("name", available_profiles())
@pytest.mark.parametrize("role", ["down", "front"])
def test_profile_export_parse_export_identical(name: str, role: str) -> None:
    radar = load_profile(name).radar(role)
    text = cfg_text(radar)
    cfg = parse_cfg(text)
    assert cfg.text() == text
    back = radar_config_from_cfg(cfg)
    assert _same_design(back, radar)
    assert cfg_text(back) == text
    for cmd in ("sensorStop", "flushCfg", "dfeDataOutputMode", "channelCfg", "adcCfg",
                "adcbufCfg", "profileCfg", "chirpCfg", "frameCfg", "lowPower", "lvdsStreamCfg",
                "compRangeBiasAndRxChanPhase", "sensorStart"):
        assert cfg.get(cmd) is not None, cmd
    assert text.splitlines()[-1] == "sensorStart"


@st.composite
def valid_radar(draw: st.DrawFn) -> RadarConfig:
    down = draw(st.booleans())
    samples = draw(st.sampled_from([32, 64, 96, 128, 256]))
    fs = draw(st.integers(2000, 10000))
    adc_start = draw(st.floats(2.0, 10.0)).__round__(2)
    adc_time = samples / (fs / 1000)
    ramp = round(adc_start + adc_time + draw(st.floats(0.5, 5.0)), 2)
    max_slope = 3900.0 / ramp
    slope = round(draw(st.floats(5.0, min(max_slope, 100.0))), 3)
    idle = round(draw(st.floats(7.0, 300.0)), 2)
    order = [1, 2, 4] if down else [1, 4]
    tc = idle + ramp
    loops = draw(st.integers(1, 64))
    active_ms = loops * tc * len(order) / 1000
    period = round(active_ms + 0.5 + draw(st.floats(0.0, 50.0)), 3)
    phase = tuple(round(x, 5) for x in draw(st.lists(st.floats(-1, 1), min_size=24,
                                                     max_size=24)))
    return RadarConfig(
        board="xwr6843isk-ods" if down else "iwr1843boost",
        start_freq_ghz=60.0 if down else 77.0,
        idle_us=idle, adc_start_us=adc_start, ramp_end_us=ramp, slope_mhz_us=slope,
        samples=samples, sample_rate_ksps=fs, tx_order=order,
        loops_per_frame=loops, frame_period_ms=period,
        range_bias_m=round(draw(st.floats(-0.5, 0.5)), 4), rx_phase_comp=phase,
        iq_swap=draw(st.booleans()), adc_bits=draw(st.sampled_from([12, 14, 16])),
        adc_format=draw(st.sampled_from(["real", "complex1x", "complex2x"])),
    )


@settings(max_examples=150, deadline=None)
@given(valid_radar())
def test_roundtrip_over_random_designs(radar: RadarConfig) -> None:
    text = cfg_text(radar)
    back = radar_config_from_cfg(parse_cfg(text))
    assert _same_design(back, radar)
    assert cfg_text(back) == text


def test_comments_and_unknown_commands_are_kept() -> None:
    text = (DATA / "68xx_profile_3d.cfg").read_text() + "fancyNewCmd 1 2 3\n"
    cfg = parse_cfg(text, "x.cfg")
    assert cfg.platform() == "xWR68xx"
    assert any("unknown command 'fancyNewCmd'" in w for w in cfg.warnings)
    assert cfg.all("fancyNewCmd")[0].args == ["1", "2", "3"]
    assert "fancyNewCmd 1 2 3" in cfg.text()


def test_crlf_blank_lines_and_tabs_parse() -> None:
    text = (DATA / "6843ods_doppler_v0.cfg").read_text().replace("\n", "\r\n\r\n")
    text = text.replace("adcCfg 2 1", "adcCfg\t2  1")
    r = radar_config_from_cfg(parse_cfg(text))
    assert r.adc_bits == 16 and r.adc_format == "complex1x"


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("frameCfg 0 2 20 0 33 1 0\n", ""),
         "missing required command(s): frameCfg"),
        (lambda t: t.replace("adcCfg 2 1", "adcCfg 2"), "adcCfg takes 2 arguments, got 1"),
        (lambda t: t.replace("profileCfg 0 60 460", "profileCfg 0 sixty 460"),
         "startFreq 'sixty' is not a number"),
        (lambda t: t.replace("chirpCfg 2 2 0 0 0 0 0 4", "chirpCfg 2 2 1 0 0 0 0 4"),
         "mixes profiles"),
        (lambda t: t.replace("adcbufCfg -1 0 1 1 1", "adcbufCfg -1 1 1 1 1"), "contradicts adcCfg"),
        (lambda t: t.replace("channelCfg 15 7 0", "channelCfg 15 3 0"), "txChannelEn 3 disables"),
        (lambda t: t.replace("frameCfg 0 2 20", "frameCfg 0 3 20"), "chirp 3, which no chirpCfg"),
        (lambda t: t.replace("frameCfg 0 2 20 0 33", "frameCfg 0 2 20 0 nan"), "not finite"),
    ],
)
def test_bad_cfgs_name_the_line_and_field(edit, message: str) -> None:  # type: ignore[no-untyped-def]
    text = edit((DATA / "6843ods_doppler_v0.cfg").read_text())
    with pytest.raises(ConfigError) as err:
        radar_config_from_cfg(parse_cfg(text, "bad.cfg"))
    assert message in str(err.value)
    assert "bad.cfg" in str(err.value)
