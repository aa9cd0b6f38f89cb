"""`batmobility profiles from-cfg`: a profile for any downward cfg, the model that serves it,
and one-line refusals naming the nearest profile and the parameter."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from batmobility.cli import app
from onboard_agent.errors import ConfigError
from onboard_agent.radar.cfg import parse_cfg, radar_config_from_cfg
from onboard_agent.radar.fromcfg import profile_for_cfg, profile_for_front_cfg, window_samples
from onboard_agent.radar.profile import load_profile

DATA = Path(__file__).parent / "data"
LAB = (DATA / "6843ods_doppler_v0.cfg").read_text()


def lab_with(frame: str) -> str:
    return "\n".join(frame if line.startswith("frameCfg") else line
                     for line in LAB.splitlines()) + "\n"


def test_lab_cfg_is_served_by_the_30hz_model_with_its_own_chirps_and_calibration() -> None:
    radar = radar_config_from_cfg(parse_cfg(LAB))
    p = profile_for_cfg(radar, "lab")
    assert p.model_profile == "30hz" and p.model == "micro" and p.heatmap_shape == (2, 24, 24)
    assert p.down == radar.model_copy(update={"required_range_m": None,
                                              "frame_period_ms": p.down.frame_period_ms})
    assert p.down.range_bias_m == pytest.approx(-0.12)
    assert p.flow.integration_time_ms == 100.0 and p.fifo_loops == 61
    assert p.front == load_profile("30hz").front.model_copy(
        update={"frame_period_ms": p.down.frame_period_ms})


@pytest.mark.parametrize("text, message", [
    ((DATA / "68xx_profile_3d.cfg").read_text(),
     "nearest profile 15hz: chirpCfg TX order [1, 4, 2] / channelCfg rxChannelEn 15: the "
     "sub-arrays need TX order [1, 2, 4]"),
    (lab_with("frameCfg 0 2 20 0 200 1 0"),
     "nearest profile 15hz: frameCfg framePeriodicity 200 ms exceeds T_int 140 ms of profile "
     "15hz"),
    (lab_with("frameCfg 0 2 2 0 33 1 0"),
     "nearest profile 30hz: doppler resolution 0.267 m/s over T_int 100 ms is coarser than "
     "the 0.135 m/s rows of profile 30hz's model"),
])
def test_refusal_names_the_nearest_profile_and_the_parameter(text: str, message: str) -> None:
    radar = radar_config_from_cfg(parse_cfg(text))
    with pytest.raises(ConfigError) as err:
        profile_for_cfg(radar, "x")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_from_cfg_cli_writes_a_profile_that_loads(tmp_path: Path) -> None:
    out = tmp_path / "lab.toml"
    res = CliRunner().invoke(app, ["profiles", "from-cfg", str(DATA / "6843ods_doppler_v0.cfg"),
                                   "--name", "lab", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "profile lab, served by the 30hz flow model (micro, 24 x 24)" in res.output
    assert "radial speeds above 0.80 m/s alias" in res.output
    p = load_profile(out)
    assert p.name == "lab" and p.model_path.name == "flow_30hz.onnx"
    assert p.flow.doppler_span_m_s == pytest.approx((-1.6353, 1.6107), abs=1e-4)


def test_forward_lab_cfg_is_served_on_the_collision_grid(tmp_path: Path) -> None:
    radar = radar_config_from_cfg(parse_cfg((DATA / "1843_doppler_v0.cfg").read_text()))
    p = profile_for_front_cfg(radar, "f")
    ref = load_profile("30hz")
    assert p.front.samples == 128 and p.front.loops_per_frame == 20
    assert p.obstacle.range_rows == pytest.approx((0.0, ref.front.range_resolution_m, 39))
    assert window_samples(p.front, ref.front.range_resolution_m) == 77  # 1.92 GHz of sweep
    assert p.obstacle.log_power_offset == pytest.approx(2 * math.log(31.5 / 38.0), abs=1e-9)
    assert p.down.frame_period_ms == pytest.approx(33.0) and p.model_profile == "30hz"
    out = tmp_path / "f.toml"
    res = CliRunner().invoke(app, ["profiles", "from-cfg", str(DATA / "1843_doppler_v0.cfg"),
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "forward radar served by the 30hz collision grid (39 range rows of 0.0781 m" \
        in res.output and "first 77 of 128 samples" in res.output
    assert load_profile(out).obstacle.range_rows == p.obstacle.range_rows


def test_forward_cfg_refusal_names_the_nearest_profile_and_the_parameter() -> None:
    radar = radar_config_from_cfg(parse_cfg((DATA / "1843_range_v0.cfg").read_text()))
    with pytest.raises(ConfigError, match=r"nearest profile 30hz: chirpCfg TX order \[1, 4, 2\]"):
        profile_for_front_cfg(radar, "x")
    few = radar_config_from_cfg(parse_cfg((DATA / "1843_doppler_v0.cfg").read_text().replace(
        "frameCfg 0 1 20 0 33 1 0", "frameCfg 0 1 4 0 33 1 0")))
    with pytest.raises(ConfigError, match="frameCfg numLoops 4: fewer Capon snapshots"):
        profile_for_front_cfg(few, "x")
