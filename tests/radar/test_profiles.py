"""Profiles and chirp designs: derived quantities against hand computation, and limits."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from onboard_agent.errors import ConfigError
from onboard_agent.radar.boards import load_board
from onboard_agent.radar.cfg import parse_cfg, radar_config_from_cfg
from onboard_agent.radar.profile import available_profiles, load_profile, profile_from_dict
from onboard_agent.tomlio import read_toml

DATA = Path(__file__).parent / "data"
C = 299_792_458.0


def test_shipped_profiles_match_paper_table1() -> None:
    table = {
        "15hz": (15, 140, 6, 3, (24, 24), "mini"),
        "30hz": (30, 100, 3, 4, (24, 24), "micro"),
        "40hz": (40, 75, 6, 6, (24, 24), "micro"),
        "50hz": (50, 60, 6, 12, (12, 24), "nano"),
    }
    assert available_profiles() == list(table)
    for name, (rate, tint, res, k, mn, model) in table.items():
        p = load_profile(name)
        assert p.update_rate_hz == rate
        assert p.flow.integration_time_ms == tint
        assert p.flow.theta_res_deg == res and p.flow.theta_max_deg == 60
        assert p.flow.range_subsample == k
        assert (p.flow.heatmap_rows, p.flow.heatmap_cols) == mn
        assert p.model == model
        # The paper's operating envelope, with TDM v_max (N_tx x T_c).
        assert 1.5 <= p.down.v_max_m_s <= 2.0
        assert 3.0 <= p.down.max_range_m <= 5.0 + 1e-9
        assert p.down.usable_range_m >= 4.0
        assert abs(p.realised_integration_ms - tint) <= p.frame_period_ms / p.down.loops_per_frame
        assert p.front.num_virtual == 8 and p.down.num_virtual == 12


def test_derived_quantities_example_a_by_hand() -> None:
    """xwr_raw_ros 6843ods_doppler_v0 (docs/profiles.md formulas, worked by hand)."""
    r = radar_config_from_cfg(parse_cfg((DATA / "6843ods_doppler_v0.cfg").read_text()))
    assert r.board == "xwr6843isk-ods"
    assert r.chirp_period_us == 500 and r.loop_time_us == 1500
    assert r.adc_time_us == pytest.approx(32.0)
    assert r.bandwidth_ghz == pytest.approx(3.2)
    assert r.range_resolution_m == pytest.approx(C / (2 * 3.2e9))
    assert r.max_range_m == pytest.approx(2e6 * C / (2 * 100e12))
    fc = 60.0 + 100 * (7 + 16) / 1000
    assert r.center_freq_ghz == pytest.approx(fc)
    lam = C / (fc * 1e9)
    assert r.wavelength_m == pytest.approx(lam)
    assert r.v_max_m_s == pytest.approx(lam / (4 * 1.5e-3))
    assert r.v_max_m_s == pytest.approx(0.80, abs=0.005)
    assert r.v_res_m_s == pytest.approx(lam / (2 * 20 * 1.5e-3))
    assert r.duty_cycle == pytest.approx(30 / 33)
    assert r.bytes_per_frame == 64 * 4 * 4 * 3 * 20 == 61440
    assert r.data_rate_mbps == pytest.approx(61440 * 8 / 0.033 / 1e6)
    assert r.range_bias_m == -0.12
    assert r.tx_order == [1, 2, 4]


def test_derived_quantities_example_b_by_hand() -> None:
    r = radar_config_from_cfg(parse_cfg((DATA / "1843_doppler_v0.cfg").read_text()))
    assert r.board == "iwr1843boost"
    assert r.num_tx == 2 and r.num_virtual == 8 and r.tx_mask == 5
    assert r.loop_time_us == 800
    assert r.max_range_m == pytest.approx(4e6 * C / (2 * 100e12))
    assert r.v_max_m_s == pytest.approx(1.18, abs=0.01)
    assert r.bytes_per_frame == 81920
    assert r.duty_cycle == pytest.approx(16 / 33)


@pytest.mark.parametrize(
    "name, board",
    [
        ("6843ods_doppler_v0.cfg", "xwr6843isk-ods"),
        ("68xx_profile_3d.cfg", "xwr6843isk-ods"),
        ("1843_doppler_v0.cfg", "iwr1843boost"),
        ("1843_range_v0.cfg", "iwr1843boost"),
    ],
)
def test_ti_example_cfgs_parse_and_validate(name: str, board: str) -> None:
    cfg = parse_cfg((DATA / name).read_text(), name)
    r = radar_config_from_cfg(cfg)
    assert r.board == board
    assert r.problems() == []
    assert cfg.warnings == []


def test_profile_3d_reads_rx_gain_code_and_tx_order() -> None:
    r = radar_config_from_cfg(parse_cfg((DATA / "68xx_profile_3d.cfg").read_text()))
    assert r.rx_gain_db == 30  # 158 carries RF gain target bits 7:6
    assert r.tx_order == [1, 4, 2]
    assert r.samples == 256


def _tweak(section: str, **changes: object) -> dict[str, object]:
    data = read_toml(Path("configs/profiles/40hz.toml"))
    if section:
        data[section] = {**data[section], **changes}  # type: ignore[dict-item]
    else:
        data.update(changes)
    return data


LIMIT_CASES = [
    ("down", {"start_freq_ghz": 58.0}, "outside the 60-64 GHz band"),
    ("down", {"ramp_end_us": 80.0}, "= 4.80 GHz exceeds the 4 GHz band of xwr6843isk-ods"),
    ("down", {"start_freq_ghz": 62.0}, "above the 64 GHz band edge"),
    ("front", {"slope_mhz_us": 120.0}, "exceeds the max slope 100 MHz/us"),
    ("down", {"sample_rate_ksps": 1000}, "digOutSampleRate: 1000 ksps is outside 2000..12500"),
    ("down", {"samples": 128}, "exceeds the ramp end 40 us"),
    ("front", {"samples": 2048, "ramp_end_us": 2000.0, "slope_mhz_us": 1.0}, "ADC buffer"),
    ("down", {"idle_us": 1.0}, "below the minimum 5 us for a 2.40 GHz sweep"),
    ("down", {"rx_gain_db": 60}, "rxGain: 60 dB is outside 30..48"),
    ("front", {"tx_backoff_db": 25}, "backoff 25 dB exceeds 20 dB"),
    ("front", {"loops_per_frame": 300}, "numLoops: 300 exceeds the max 255"),
    ("front", {"num_frames": 70000}, "numFrames: 70000 exceeds"),
    ("front", {"loops_per_frame": 250}, "inter-frame minimum"),
    ("front", {"idle_us": 3.0, "ramp_end_us": 22.0, "adc_start_us": 1.0, "samples": 512,
               "sample_rate_ksps": 25000, "adc_format": "real", "slope_mhz_us": 20.0},
     "LVDS lanes"),
    ("down", {"required_range_m": 30.0}, "IF bandwidth"),
    ("down", {"required_range_m": 4.8}, "above the usable IF"),
    ("down", {"tx_order": [1, 2]}, "needs 12 virtual channels"),
]


@pytest.mark.parametrize("section, changes, message", LIMIT_CASES)
def test_every_limit_trips_with_a_message(
    section: str, changes: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError) as err:
        profile_from_dict(_tweak(section, **changes), "test.toml")
    assert message in str(err.value)
    assert "test.toml" in str(err.value)


@pytest.mark.parametrize(
    "section, changes, message",
    [
        ("flow", {"integration_time_ms": 10.0}, "shorter than one 25 ms frame"),
        # the tuner once took T_int = 1000 ms as valid
        ("flow", {"integration_time_ms": 1000.0}, "at 40 Hz T_int may be at most 350 ms"),
        ("flow", {"heatmap_rows": 200, "heatmap_cols": 200}, "exceeds the 111 doppler bins"),
        ("flow", {"heatmap_rows": 6, "heatmap_cols": 6}, "input model 'micro' needs"),
        ("flow", {"theta_res_deg": 7.0}, "not a whole number"),
        ("flow", {"range_subsample": 65}, "less than or equal to 64"),
        ("obstacle", {"max_range_m": 8.0}, "exceeds the front radar's max range"),
        ("", {"model": "resnet50"}, "model"),
        ("", {"update_rate_hz": -1}, "update_rate_hz"),
    ],
)
def test_profile_consistency(section: str, changes: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as err:
        profile_from_dict(_tweak(section, **changes), "test.toml")
    assert message in str(err.value)


def test_unknown_profile_and_board_list_known_ones() -> None:
    with pytest.raises(ConfigError, match="known profiles: 15hz, 30hz, 40hz, 50hz"):
        load_profile("45hz")
    with pytest.raises(ConfigError, match="known boards"):
        load_board("awr2944")


def test_board_geometry_matches_architecture() -> None:
    ods = load_board("xwr6843isk-ods")
    pos = ods.virtual_positions()
    grid = {tuple(p): i + 1 for i, p in enumerate(pos.tolist())}
    assert [grid.get((0, c)) for c in range(4)] == [1, 4, 5, 8]
    assert [grid.get((1, c)) for c in range(4)] == [2, 3, 6, 7]
    assert [grid.get((2, c)) for c in range(2, 4)] == [9, 12]
    assert [grid.get((3, c)) for c in range(2, 4)] == [10, 11]
    assert ods.rx_phase_signs().tolist() == [1, -1, -1, 1]
    boost = load_board("iwr1843boost")
    cols = boost.virtual_positions()[:, 1].tolist()
    assert cols == list(range(8))
    assert math.isclose(boost.band_width_ghz, 5.0)


def test_a_huge_slope_is_refused_not_overflowed() -> None:
    """The ground station's fuzz found it: freqSlopeConst 1e308 passed the schema, then the
    firmware rounding (floor of slope / LSB = inf) raised OverflowError inside /api/validate
    (a 500). Now the value itself is refused."""
    radar = load_profile("40hz").front
    with pytest.raises(ValueError, match="slope_mhz_us"):
        type(radar).model_validate({**radar.model_dump(), "slope_mhz_us": 1e308})
