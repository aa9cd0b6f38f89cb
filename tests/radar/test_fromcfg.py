"""`batmobility profiles from-cfg`: a profile for any downward cfg, the model that serves it,
and one-line refusals naming the nearest profile and the parameter."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from onboard_agent.cli import app
from onboard_agent.errors import ConfigError
from onboard_agent.radar.cfg import parse_cfg, radar_config_from_cfg
from onboard_agent.radar.fromcfg import profile_for_cfg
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
